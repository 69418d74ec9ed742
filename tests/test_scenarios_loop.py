"""Scenarios in the emulator's period loop: what reaches the bus."""

from pathlib import Path

import can
import cantools
import pytest

from epc_hil.codec import EcuCodec, PlantCodec, load
from epc_hil.runtime.bus import BusLink
from epc_hil.runtime.clock import VirtualClock
from epc_hil.runtime.loop import PeriodLoop
from epc_hil.scenarios.engine import ScenarioRun
from epc_hil.scenarios.faults import GROUPS
from epc_hil.scenarios.format import parse_scenario
from test_scenarios_engine import RampPlant

DBC = cantools.database.load_file(Path(__file__).resolve().parents[1] / "dbc" / "epc.dbc")
DIAG = DBC.get_message_by_name("EPC_Diag")


def loop_run(channel, events, seconds, host=lambda t: []):
    """The emulator with ``events`` on the virtual clock, a test host sending ``host(t)``
    before each period; the scenario run and the frames the host saw, by time."""
    s = parse_scenario({"name": "t", "description": "d", "duration": seconds, "events": events}, Path("t.toml"))
    listener = can.Bus(interface="virtual", channel=channel)
    link = BusLink(lambda: can.Bus(interface="virtual", channel=channel), lambda t, text: None)
    run = ScenarioRun(s)
    emulator = PeriodLoop(link, PlantCodec(load()), RampPlant(), VirtualClock(1e-3), scenario=run)
    seen = []
    try:
        for _ in range(round(seconds / 1e-3)):
            t = emulator.stepper.t
            for frame in host(t):
                listener.send(frame)
            emulator.step()
            while (msg := listener.recv(timeout=0)) is not None:
                seen.append((t, emulator.codec.message_of(msg), msg))
    finally:
        emulator.close()
        listener.shutdown()
    return run, seen


def test_the_status_frame_carries_the_active_fault_groups(request):
    events = [{"id": "s", "at": 0.25, "apply": "sensor.offset", "signal": "x_pst", "offset": 1e-3},
              {"id": "b", "at": 0.45, "apply": "bus.drop", "message": "EPC_Currents", "every": 2},
              {"at": 0.65, "clear": "s"}]
    _, seen = loop_run(request.node.name, events, 0.8)
    bits = [(t, DBC.decode_message(DIAG.frame_id, msg.data)["ActiveFaults"])
            for t, name, msg in seen if name == "EPC_Diag"]
    sensor, bus = 1 << GROUPS.index("sensor"), 1 << GROUPS.index("bus")
    assert [b for t, b in bits] == [0, 0, 0, sensor, sensor, sensor | bus, sensor | bus, bus]


def test_a_dropped_message_is_missing_from_the_bus_and_the_others_are_not(request):
    _, seen = loop_run(request.node.name, [{"at": 0.1, "apply": "bus.drop", "message": "EPC_Chamber"}], 0.2)
    chamber = [t for t, name, _ in seen if name == "EPC_Chamber"]
    assert chamber and max(chamber) < 0.1
    assert max(t for t, name, _ in seen if name == "EPC_Currents") > 0.15


def test_the_test_hosts_trigger_frame_fires_its_event(request):
    host_codec = EcuCodec(load())
    host = lambda t: [host_codec.control_frame("TriggerEvent", 5, t)] if abs(t - 0.05) < 1e-9 else []
    run, _ = loop_run(request.node.name, [{"id": "sticky", "trigger": 5, "apply": "mechanic.friction", "factor": 3.0},
                                          {"id": "other", "trigger": 6, "apply": "mechanic.friction", "factor": 9.0}],
                      0.1, host)
    (record,) = run.records
    assert record.id == "sticky" and record.cause == "on host trigger 5"
    # The loop reads the request at the boundary it arrived before, ahead of the scenario step.
    assert record.t == pytest.approx(0.05)
