"""The public harness ``epc_hil.Emulator``: lock-step and real-time runs, signals by name, faults
and requests at the period boundary, scenarios and their verdicts, components in the loop."""

import gc
import threading
from pathlib import Path

import can
import numpy as np
import pytest

import epc_hil
from epc_hil import ConfigError, Emulator
from epc_hil.codec import EcuCodec
from epc_hil.plant.state import SIGNAL_NAMES
from epc_hil.runtime.hook import Component
from epc_hil.scenarios.format import parse_scenario

FILL = np.array([1.0, 1.0, 0.0, 0.0])  # both load valves open
SMALL = np.array([1.0, 0.0, 0.0, 0.0])  # the small load valve only


class Ecu:
    """An ECU in the test's thread: its command every period, what comes back decoded."""

    def __init__(self, channel, duties=FILL):
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.codec, self.duties = EcuCodec(), duties

    def __call__(self, emulator):
        while (msg := self.bus.recv(timeout=0)) is not None:
            self.codec.receive(msg, emulator.t)
        for frame in self.codec.frames_due(emulator.t, self.duties):
            self.bus.send(frame)

    def sensed(self, name):
        return float(self.codec.signals[SIGNAL_NAMES.index(name)])


@pytest.fixture
def lockstep():
    with Emulator() as emulator:
        ecu = Ecu(emulator.channel)
        yield emulator, ecu
        ecu.bus.shutdown()


def test_everything_in_all_is_importable_from_the_package():
    for name in epc_hil.__all__:
        assert getattr(epc_hil, name) is not None
    assert epc_hil.Emulator is Emulator


def test_lock_step_on_the_virtual_clock_fills_the_chamber_and_gives_signals_by_name_in_si(lockstep):
    emulator, ecu = lockstep
    p0 = emulator.signals["p_ch"]
    emulator.run_for(0.2, each_period=ecu)
    assert emulator.t == pytest.approx(0.2)
    assert emulator.signals["p_ch"] > p0 + 1e5  # Pa
    assert set(emulator.signals) == set(SIGNAL_NAMES)
    assert ecu.sensed("p_ch") == pytest.approx(emulator.signals["p_ch"], rel=0.05)  # through the bus


def test_an_injected_sensor_fault_reaches_the_frames_and_clearing_it_ends_it(lockstep):
    emulator, ecu = lockstep
    emulator.run_for(0.1, each_period=ecu)
    fault = emulator.inject("sensor.short_to_ground", signal="p_ch")
    emulator.run_for(0.05, each_period=ecu)
    assert emulator.sensed["p_ch"] == 0.0 and emulator.signals["p_ch"] > 1.5e5
    assert ecu.sensed("p_ch") == 0.0
    assert emulator.status()["active_faults"] != 0
    cleared = emulator.clear(fault)
    emulator.run_for(0.05, each_period=ecu)
    assert cleared.result(timeout=0) is True
    assert ecu.sensed("p_ch") > 1.5e5 and emulator.status()["active_faults"] == 0
    assert [(r.action, r.id, r.cause) for r in emulator.records] == [("apply", fault, "on request"),
                                                                     ("clear", fault, "on request")]


@pytest.mark.parametrize("fault, params, names", [
    ("sensor.stuck", {"signal": "no_such_signal"}, "signal"),
    ("bus.drop", {"message": "NoSuchMessage"}, "message"),
    ("no.such_fault", {}, "no.such_fault"),
])
def test_a_bad_fault_is_refused_at_once_naming_the_key(lockstep, fault, params, names):
    emulator, _ = lockstep
    with pytest.raises(ConfigError, match=names):
        emulator.inject(fault, **params)


def test_a_model_fault_acts_on_the_plant_for_its_duration(lockstep):
    emulator, ecu = lockstep
    ecu.duties = SMALL
    emulator.inject("valve.stuck_closed", valve="sl", duration=0.1)
    emulator.run_for(0.1, each_period=ecu)
    assert emulator.signals["p_ch"] < 1.1e5  # the only valve commanded cannot open
    emulator.run_for(0.1, each_period=ecu)
    assert emulator.signals["p_ch"] > 1.2e5
    assert [r.action for r in emulator.records] == ["apply", "expire"]


def test_pause_and_reset_are_done_at_the_next_boundary(lockstep):
    emulator, ecu = lockstep
    emulator.run_for(0.1, each_period=ecu)
    emulator.pause()
    emulator.run_for(0.05, each_period=ecu)
    t, p = emulator.t, emulator.signals["p_ch"]
    emulator.run_for(0.05, each_period=ecu)
    assert emulator.t == t and emulator.signals["p_ch"] == p and emulator.status()["run_state"] == "Paused"
    emulator.resume()
    emulator.reset()
    emulator.run_for(0.001)
    assert emulator.signals["p_ch"] == pytest.approx(1e5)  # the engaged start: an exhausted chamber


class Counting(Component):
    def __init__(self):
        self.boundaries, self.frames_seen, self.closed = 0, 0, False

    def receive(self, msg, t_bus):
        self.frames_seen += 1
        return msg.arbitration_id == 0x18EAFFF9  # a J1939 request: this component's, not the codec's

    def boundary(self, loop, t):
        self.boundaries += 1

    def frames_due(self, t_bus):
        return [can.Message(arbitration_id=0x18FECA8C, data=bytes(8))] if self.boundaries == 1 else []

    def close(self, loop):
        self.closed = True


def test_components_see_every_boundary_and_frame_and_send_their_own():
    component = Counting()
    with Emulator(components=[component]) as emulator:
        with can.Bus(interface="virtual", channel=emulator.channel) as peer:
            peer.send(can.Message(arbitration_id=0x18EAFFF9, data=bytes(3)))
            emulator.run_for(0.01)
            ids = {m.arbitration_id for m in iter(lambda: peer.recv(timeout=0), None)}
        assert component.boundaries == 10 and component.frames_seen == 1
        assert sum(emulator.codec.counts.values()) == 0  # taken by the component, not counted by the codec
        assert 0x18FECA8C in ids
    assert component.closed


def test_in_real_time_requests_from_another_thread_are_done_in_the_loops_thread():
    with Emulator() as emulator:
        emulator.start()
        emulator.wait_until(lambda e: e.t > 0.05, timeout=60)
        threads = []
        done = emulator.at_boundary(lambda e: threads.append(threading.current_thread().name) or e.t)
        t = done.result(timeout=10)
        assert threads == ["epc-hil emulator"] and t > 0.05
        assert emulator.running
        emulator.stop()
        assert not emulator.running and emulator.summary()["cycles"] > 50


def test_a_scenario_runs_lock_step_and_gives_its_verdicts():
    path = Path(__file__).parents[1] / "scenarios" / "chamber-leak.toml"
    with Emulator(bus=False, scenario=path) as emulator:
        outcome = emulator.run_scenario()
    assert outcome.passed and outcome.verdicts and emulator.verdicts == outcome.verdicts
    assert outcome.t_end == pytest.approx(outcome.scenario.duration)


def test_lock_step_runs_keep_what_lived_before_them_out_of_the_collectors_view():
    """A full collection of what the start-up left costs as much CPU as a closed-loop run."""
    path = Path(__file__).parents[1] / "scenarios" / "chamber-leak.toml"
    frozen = []
    with Emulator(bus=False, scenario=path) as emulator:
        emulator.run_for(0.002, each_period=lambda e: frozen.append(gc.get_freeze_count()))
    with Emulator(bus=False, scenario=path) as emulator:
        emulator.run_scenario(each_period=lambda e: frozen.append(gc.get_freeze_count()))
    assert min(frozen) > 10_000 and gc.get_freeze_count() == 0


def test_a_real_time_scenario_is_decided_when_the_outcome_is_taken():
    scenario = parse_scenario({"name": "n", "description": "d", "duration": 0.2,
                               "expect": [{"name": "never full", "never": "p_ch > 1.2e5"}]}, Path("t.toml"))
    with Emulator(scenario=scenario) as emulator:
        emulator.start()
        emulator.wait_until(lambda e: e.t >= 0.25, timeout=60)
        outcome = emulator.outcome()
    assert outcome.passed and not emulator.running


def test_without_a_scenario_there_are_no_verdicts(lockstep):
    emulator, _ = lockstep
    with pytest.raises(ConfigError, match="no scenario"):
        emulator.outcome()
