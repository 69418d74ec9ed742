"""The reference ECU as a J1939 node, closed-loop against the emulator on the virtual clock:
it claims its address before it commands, reads the actuator's DM1, and its fault watch
stops on a red stop lamp while an amber warning alone latches nothing."""

from pathlib import Path

from epc_hil.j1939.dtc import LAMPS, Dtc
from epc_hil.ecu.watch import FaultWatch, WatchParams
from epc_hil.emulator import Emulator
from epc_hil.scenarios.format import parse_scenario


def closed_loop(events):
    """A closed-loop run against the reference ECU; its outcome and the ECU's bus node."""
    scenario = parse_scenario({"name": "ecu", "description": "d", "duration": 1.0,
                               "ecu": {"step": [{"at": 0.05, "setpoint_mm": 10.0}]}, "events": events},
                              Path("ecu.toml"))
    with Emulator(scenario=scenario, network=True) as emulator:
        outcome = emulator.run_scenario()
        return outcome, emulator.reference_ecu


def test_red_stop_lamp_from_a_shorted_power_stage_stops_the_ecu():
    outcome, node = closed_loop([{"at": 0.5, "apply": "valve.power_stage", "valve": "bl", "mode": "shorted"}])
    fault = node.ecu.fault
    assert fault is not None and fault.kind == "actuator-stop" and "SPN 520201 FMI 3" in fault.detail
    assert 0.5 <= fault.t <= 0.51
    assert node.j1939.address == 0x03 and node.j1939.counts["address_claims"] == 1
    assert any("actuator DM1: SPN 520201 FMI 3 (x1)" in e.text for e in node.ecu.notices)


def test_amber_warning_alone_is_told_and_kept_but_latches_nothing():
    outcome, node = closed_loop([{"at": 0.5, "apply": "sensor.short_to_ground", "signal": "T_ch"}])
    assert node.ecu.fault is None and node.ecu.dtcs == [Dtc(520194, 4)]
    assert abs(outcome.t_end - 1.0) < 2e-3  # the run covered its duration after the boot


def test_watch_latches_on_the_red_lamp_only():
    watch = FaultWatch(WatchParams(), 0.0)
    watch.diagnostics(1.0, 0b01 << LAMPS["amber"], [Dtc(520192, 4)])
    assert watch.fault is None
    watch.diagnostics(2.0, 0b01 << LAMPS["red"], [Dtc(168, 1)])
    assert watch.fault.kind == "actuator-stop" and watch.fault.t == 2.0
