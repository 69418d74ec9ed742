"""The reference ECU as a J1939 node, closed-loop against the emulator on the virtual clock:
it claims its address before it commands, reads the actuator's DM1, and its fault watch
stops on a red stop lamp while an amber warning alone latches nothing."""

from pathlib import Path

import can
import pytest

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


def test_watch_latches_when_the_actuators_dm1_stops_and_not_before_one_came():
    watch = FaultWatch(WatchParams(), 0.0)

    def tick(t):  # the sensor frames go on
        watch.sensors(t, {"p_ch": 2e5, "x_pst": 0.0})
        watch.tick(t)

    for t in (1.0, 50.0):
        tick(t)
    assert watch.fault is None  # no DM1 ever: a bus without J1939
    watch.dm1_heard(51.0)
    tick(54.0)
    assert watch.fault is None  # 3 s: three DM1 cycles, still within
    tick(54.01)
    assert watch.fault.kind == "dm1-timeout" and watch.fault.t == 54.01 and "for 3.0 s" in watch.fault.detail


def test_the_ecu_stops_when_the_actuators_dm1_stops_while_its_sensor_frames_go_on():
    scenario = parse_scenario({"name": "ecu", "description": "d", "duration": 5.0,
                               "ecu": {"step": [{"at": 0.05, "setpoint_mm": 10.0}]}}, Path("ecu.toml"))
    with Emulator(scenario=scenario, network=True) as emulator:
        node = emulator.loop.j1939
        frames_due, dm1s = node.frames_due, []

        def without_dm1_after_1_5_s(t, faults=()):
            frames = frames_due(t, faults)
            if t > 1.5:  # the bus's clock: its DM1 at 1.25 s (after the hold-off) is the last
                return [f for f in frames if (f.arbitration_id >> 8) & 0xFFFF != 0xFECA]
            dm1s.extend(t for f in frames if (f.arbitration_id >> 8) & 0xFFFF == 0xFECA)
            return frames

        node.frames_due = without_dm1_after_1_5_s
        emulator.run_scenario()
        fault = emulator.reference_ecu.ecu.fault
    assert dm1s[-1] == pytest.approx(1.25, abs=1e-3)
    assert fault is not None and fault.kind == "dm1-timeout"
    # on the ECU's clock (simulated time, which starts once the actuator is on the network, 0.25 s
    # into the bus's): 3 s after the last DM1, within two command periods (its drain, the tick)
    assert fault.t - (dm1s[-1] - 0.25) == pytest.approx(3.0, abs=11e-3)


def test_a_request_for_the_ecus_command_message_is_answered_by_it_not_nacked():
    scenario = parse_scenario({"name": "ecu", "description": "d", "duration": 0.6,
                               "ecu": {"step": [{"at": 0.05, "setpoint_mm": 10.0}]}}, Path("ecu.toml"))
    with Emulator(scenario=scenario, network=True) as emulator:
        tap = can.Bus(interface="virtual", channel=emulator.channel)
        seen, asked = [], []

        def ask_once_at_0_5_s(e):
            if e.t >= 0.5 and not asked:  # from a third node, 0x27, to the ECU (0x03)
                tap.send(can.Message(arbitration_id=0x18EA0327, is_extended_id=True,
                                     data=(0xFF10).to_bytes(3, "little")))
                asked.append(e.t)
            while (m := tap.recv(timeout=0)) is not None:
                seen.append((e.t, m.arbitration_id))

        try:
            emulator.run_scenario(each_period=ask_once_at_0_5_s)
        finally:
            tap.shutdown()
        node = emulator.reference_ecu.j1939
    assert node.counts["answered"] == 1 and node.counts["nacks"] == 0
    assert not [i for _, i in seen if i & 0x3FF00FF == 0x0E80003]  # no acknowledgement from the ECU
    # the ECU's next tick sends its command message, the answer, within one of its periods
    after = [t for t, i in seen if i == 0x0CFF1003 and t > asked[0]]
    assert after and after[0] - asked[0] <= emulator.reference_ecu.period + 2e-3
