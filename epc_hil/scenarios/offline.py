"""Offline scenario runs on the virtual clock, with the file's ``[[commands]]`` playing the ECU.

The order within a period is the runtime loop's (``epc_hil.runtime.loop``): at the boundary
t, the command, the scenario step, the signals of the state at t and the sensor faults; then
the plant advances one period. No bus is involved, so bus faults are logged and counted in
the fault bits but change nothing here: they act in runs through the loop.
"""

import bisect

import numpy as np

from epc_hil.codec.database import Matrix, load
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.errors import SimulationError
from epc_hil.plant.state import D_NOMINAL, N_INPUTS
from epc_hil.scenarios.engine import ScenarioRun
from epc_hil.scenarios.format import Scenario
from epc_hil.scenarios.report import Outcome


class ScriptedCommands:
    """The ECU's part in an offline run, in the codec's place: duty steps held until the next
    one (zeros before the first). There is no bus: the messages are those the emulator would
    send (so that bus faults are checked against them), no frame is ever one of them, and the
    transmit settings go nowhere."""

    def __init__(self, steps, sent_messages: frozenset[str]):
        self.times = [at for at, _ in steps]
        self.duties = [u for _, u in steps]
        self.off = np.zeros(N_INPUTS)
        self.sent_messages = sent_messages

    def command(self, t: float) -> tuple[np.ndarray, bool]:
        k = bisect.bisect_right(self.times, t + 1e-9)
        return (self.duties[k - 1] if k else self.off), False

    def message_of(self, frame) -> str:
        return ""

    def apply_tx(self, settings: dict[str, dict]) -> None:
        pass


def sent_messages(matrix: Matrix | None = None) -> frozenset[str]:
    """The messages the emulator sends with this CAN matrix: what bus faults may name."""
    return PlantCodec(matrix or load()).sent_messages


def run_offline(scenario: Scenario, stepper, matrix: Matrix | None = None, on_event=None,
                on_period=None) -> Outcome:
    """Run ``scenario`` on ``stepper`` for its duration at its period (``matrix``: the CAN
    matrix whose messages bus faults name); ``on_period(t, x, u, d, sensed)`` sees every
    boundary (a trace writer, say). A plant leaving its domain ends the run with the error in
    the outcome, the expectations decided at that time."""
    run = ScenarioRun(scenario, on_event)
    d = D_NOMINAL.copy()
    run.start(stepper, ScriptedCommands(scenario.commands, sent_messages(matrix)), d)
    n = scenario.periods
    error = None
    try:
        for k in range(n + 1):
            t = stepper.t
            run.step(t, d)
            sensed = run.sense(t, stepper.signals(run.u, d))
            if on_period is not None:
                on_period(t, stepper.x, run.u, d, sensed)
            if k < n:
                stepper.advance(run.u, d, scenario.period)
    except SimulationError as exc:
        error = str(exc)
    return Outcome(scenario, run.finish(stepper.t), run.records, stepper.t, error)
