"""Closed-loop scenario runs: the emulator's period loop and the reference ECU on a private
in-process bus, both on the virtual clock, so that every fault acts as it would on a bench
(a dropped sensor frame is one the ECU never sees) and a run repeats exactly."""

import itertools

import can

from epc_hil.codec.database import Matrix, load
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.ecu.controller import ClutchEcu, EcuParams
from epc_hil.ecu.node import EcuNode
from epc_hil.errors import SimulationError
from epc_hil.runtime.bus import BusLink
from epc_hil.runtime.clock import VirtualClock
from epc_hil.runtime.log import PlantTrace
from epc_hil.runtime.loop import Emulator
from epc_hil.scenarios.engine import ScenarioRun
from epc_hil.scenarios.format import Scenario
from epc_hil.scenarios.report import Outcome

_channels = itertools.count()


def run_closed_loop(scenario: Scenario, stepper, matrix: Matrix | None = None, on_event=None,
                    on_period=None, trace: PlantTrace | None = None) -> Outcome:
    """Run ``scenario`` with its ``[ecu]`` program for its duration; ``on_period(emulator,
    node)`` sees every period; ``trace`` records the plant. The ECU ticks at its command
    frame's cycle time."""
    matrix = matrix or load()
    channel = f"epc-hil-scenario-{next(_channels)}"
    plant_bus = can.Bus(interface="virtual", channel=channel)
    ecu_bus = can.Bus(interface="virtual", channel=channel)
    run = ScenarioRun(scenario, on_event)
    link = BusLink(lambda: plant_bus, report=lambda t, text: None)
    emulator = Emulator(link, PlantCodec(matrix), stepper, VirtualClock(scenario.period), scenario=run,
                        trace=trace)
    steps, shift = scenario.ecu
    node = EcuNode(ecu_bus, ClutchEcu(steps, EcuParams(shift=shift)), EcuCodec(matrix))
    ecu_every = max(1, round(node.period / scenario.period))
    error = None
    try:
        for k in range(scenario.periods + 1):
            if k % ecu_every == 0:
                node.tick(stepper.t)
            emulator.step()
            if on_period is not None:
                on_period(emulator, node)
    except SimulationError as exc:
        error = str(exc)
    finally:
        emulator.close()
        ecu_bus.shutdown()
    return Outcome(scenario, run.finish(stepper.t), run.records, stepper.t, error)
