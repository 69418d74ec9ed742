"""The period loop on the virtual clock and python-can's virtual bus, with an ECU on the far end."""

import gc
import math
import time

import can
import numpy as np
import pytest

from epc_hil.codec import EcuCodec, PlantCodec, load
from epc_hil.codec.frames import CRC_ERROR
from epc_hil.plant.params import load_params
from epc_hil.errors import PlantDomainError
from epc_hil.plant import params
from epc_hil.plant.state import D_NOMINAL, INPUT_NAMES, M_CH, P_CH, SIGNAL_NAMES, T_SUP, U_SUP
from epc_hil.plant.cases import initial_state
from epc_hil.solver import make_stepper
from epc_hil.runtime.bus import BusLink
from epc_hil.runtime.clock import RealTimeClock, VirtualClock
from epc_hil.runtime.log import FrameLog
from epc_hil.runtime import loop as loop_module
from epc_hil.runtime.loop import PeriodLoop
from epc_hil.solver.base import Stepper

PERIOD = 1e-3
P_CH_SIGNAL = SIGNAL_NAMES.index("p_ch")
MATRIX = load()


def duties(**md):
    u = np.zeros(len(INPUT_NAMES))
    for name, value in md.items():
        u[INPUT_NAMES.index(name)] = value
    return u


class Bench:
    """The emulator and an ECU on one virtual channel, stepped together period by period."""

    def __init__(self, channel, scenario=None, log=None, params=None):
        self.events = []
        link = BusLink(lambda: can.Bus(interface="virtual", channel=channel),
                       lambda t, text: self.events.append(text))
        stepper = make_stepper("realtime", params or load_params(), initial_state("engaged"))
        self.emulator = PeriodLoop(link, PlantCodec(MATRIX, seed=0), stepper, VirtualClock(PERIOD),
                                 scenario=scenario, frame_log=FrameLog(log) if log else None)
        self.ecu = EcuCodec(MATRIX)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.received: list[can.Message] = []
        self.sent_at: dict[str, float] = {}  # boundary of each message's newest frame

    @property
    def t(self) -> float:
        return self.emulator.stepper.t

    def step(self, u=None, send=()):
        """One period: the ECU sends its due commands (and ``send``), then the emulator's
        boundary; the ECU takes in what came back."""
        if u is not None:
            for frame in self.ecu.frames_due(self.t, u):
                self.bus.send(frame)
        for frame in send:
            self.bus.send(frame)
        self.emulator.step()
        self.names = []
        while (msg := self.bus.recv(timeout=0)) is not None:
            self.received.append(msg)
            self.names.append(self.emulator.codec.message_of(msg))
            self.sent_at[self.names[-1]] = self.t - PERIOD
            self.ecu.receive(msg, self.t)

    def run(self, seconds, u=None):
        for _ in range(round(seconds / PERIOD)):
            self.step(u)

    def close(self):
        self.emulator.close()
        self.bus.shutdown()


@pytest.fixture
def bench(request):
    b = Bench(request.node.name)
    yield b
    b.close()


def test_opening_the_load_valves_raises_the_pressure_frame_and_the_exhaust_valves_lower_it(bench):
    bench.run(0.02, duties())
    p_rest = bench.ecu.value("p_ch")
    assert p_rest == pytest.approx(1e5, rel=0.02)
    bench.run(0.15, duties(md_sl=1.0, md_bl=1.0))
    p_loaded = bench.ecu.value("p_ch")
    assert p_loaded > p_rest + 1.5e5
    bench.run(0.25, duties(md_se=1.0, md_be=1.0))
    assert bench.ecu.value("p_ch") < p_loaded - 1.0e5
    while "EPC_Chamber" not in bench.names:
        bench.step(duties(md_se=1.0, md_be=1.0))
    # The frame carries the plant's pressure at its boundary, to the DBC's resolution (1 mbar).
    assert bench.ecu.value("p_ch") == pytest.approx(bench.emulator.signals[P_CH_SIGNAL], abs=600.0)


def test_a_command_received_during_period_k_shows_in_the_frames_sent_at_the_end_of_k_plus_1(bench):
    voltages = MATRIX.messages["EPC_Voltages"]
    k = round((voltages.phase + voltages.cycle_time) / PERIOD) - 2  # its second frame ends period k+1
    bench.run((k + 1) * PERIOD, duties())  # boundaries 0..k done: this is period k
    assert bench.ecu.value("u_term_sl") == 0.0
    bench.step(send=bench.ecu.command_frames(duties(md_sl=0.6), bench.t))  # boundary k+1 takes it
    assert "EPC_Voltages" not in bench.names
    bench.step()  # boundary k+2, the end of period k+1
    assert "EPC_Voltages" in bench.names
    assert bench.ecu.value("u_term_sl") == pytest.approx(0.6 * D_NOMINAL[U_SUP], abs=0.5)
    # The plant ran period k+1 with the new duty: the coil current at its end has risen.
    assert bench.emulator.signals[SIGNAL_NAMES.index("i_sl")] > 0.01


def test_the_command_timeout_switches_the_valves_off_and_the_status_frame_says_so(bench):
    bench.run(0.1, duties(md_sl=0.6))
    assert bench.emulator.u[0] == 0.6 and not bench.emulator.timed_out
    assert bench.ecu.status["cmd_timed_out"] == 0
    bench.run(0.06)  # the ECU falls silent: 50 ms later the power stages are off
    assert bench.emulator.timed_out and not bench.emulator.u.any()
    bench.run(0.1)
    assert bench.ecu.status["cmd_timed_out"] == 1 and bench.ecu.status["cmd_timeouts"] == 1
    assert bench.ecu.value("i_sl") < 0.01
    assert bench.emulator.summary()["command_timeouts"] == 1


def test_a_frame_with_a_wrong_crc_is_counted_as_a_protection_error_and_not_applied(bench):
    bench.run(0.02, duties())
    (bad,) = bench.ecu.command_frames(duties(md_sl=1.0), bench.t)
    bad.data[0] ^= 0xFF
    bench.step(send=[bad])
    bench.step(duties())
    assert not bench.emulator.u.any()
    bench.run(0.1, duties())
    summary = bench.emulator.summary()
    assert summary["frames_in"][CRC_ERROR] == 1
    # The good frame after it skips the counter value the bad one used: a lost frame, within
    # MaxDeltaCounterInit, so counted but applied and no protection error.
    assert summary["frames_in"]["counter_some_lost"] == 1
    assert summary["protection_errors"] == 1
    assert bench.ecu.status["protection_errors"] == 1


def test_the_status_frames_carry_simulated_time_run_state_and_real_time_factor(bench):
    bench.run(0.25, duties())
    s = bench.ecu.status
    assert s["sim_time"] == pytest.approx(bench.sent_at["EPC_Status"], abs=1e-3)
    assert s["run_state"] == "Running"
    assert s["rt_factor"] == pytest.approx(1.0, abs=0.01)
    assert s["overruns"] == 0 and s["active_faults"] == 0


def test_pause_holds_the_plant_and_run_resumes_it(bench):
    bench.run(0.03, duties(md_sl=1.0))
    bench.step(duties(md_sl=1.0), send=[bench.ecu.control_frame("Pause", t=bench.t)])
    t_paused = bench.t
    bench.run(0.2, duties(md_sl=1.0))
    assert bench.t == t_paused
    assert bench.ecu.status["run_state"] == "Paused"
    bench.step(duties(md_sl=1.0), send=[bench.ecu.control_frame("Run", t=bench.t)])
    bench.run(0.01, duties(md_sl=1.0))
    assert bench.t == pytest.approx(t_paused + 0.011)


def test_reset_puts_the_plant_back_to_its_start(bench):
    x0 = bench.emulator.stepper.x.copy()
    bench.run(0.1, duties(md_sl=1.0, md_bl=1.0))
    assert bench.emulator.stepper.x[P_CH] > x0[P_CH] + 1e5
    bench.step(send=[bench.ecu.control_frame("Reset", t=bench.t)])
    # One period after the reset, with every valve closed: the start's gas, nearly its pressure.
    assert bench.emulator.stepper.x[M_CH] == pytest.approx(x0[M_CH], rel=1e-9)
    assert bench.emulator.stepper.x[P_CH] == pytest.approx(x0[P_CH], abs=1e3)
    assert bench.emulator.timed_out  # a power cycle: the command is forgotten too


class SupplyDip:
    """A scenario hook that lowers the supply voltage from 50 ms on and flags an electric fault."""

    next_step, transmits = -math.inf, True  # called at every boundary

    def __init__(self):
        self.fault_bits, self.times, self.events = 0, [], []

    def start(self, stepper, codec, d):
        self.started_with = d.copy()

    def step(self, t, d):
        self.times.append(t)
        if t >= 0.05:
            d[U_SUP], self.fault_bits = 18.0, 1 << 2

    def sense(self, t, signals, u):
        return signals

    def transmit(self, t, frames):
        return frames

    def trigger(self, t, event):
        self.events.append((t, event))


def test_the_scenario_is_called_every_period_and_its_faults_reach_the_frames(request):
    hook = SupplyDip()
    b = Bench(request.node.name, scenario=hook)
    try:
        b.run(0.03, duties())
        assert b.ecu.value("U_sup") == pytest.approx(24.0, abs=0.01)
        b.step(duties(), send=[b.ecu.control_frame("TriggerEvent", 7, t=b.t)])
        b.run(0.2, duties())
        assert b.ecu.value("U_sup") == pytest.approx(18.0, abs=0.01)
        assert b.ecu.status["active_faults"] == 4
        assert hook.times == pytest.approx([PERIOD * k for k in range(len(hook.times))])
        assert [e for _, e in hook.events] == [7]
        np.testing.assert_array_equal(hook.started_with, D_NOMINAL)
    finally:
        b.close()


def _scripted_run(channel, log):
    b = Bench(channel, log=log)
    try:
        b.run(0.05, duties(md_sl=0.8))
        b.run(0.05, duties(md_bl=1.0))
        b.run(0.1, duties(md_se=0.5, md_be=0.5))
        return [(m.arbitration_id, bytes(m.data)) for m in b.received]
    finally:
        b.close()


def test_two_runs_on_the_virtual_clock_give_the_same_frames_byte_for_byte(tmp_path):
    first = _scripted_run("determinism", tmp_path / "a.blf")
    second = _scripted_run("determinism", tmp_path / "b.blf")
    assert len(first) > 80
    assert first == second
    logged = [[(m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in can.LogReader(p)]
              for p in (tmp_path / "a.blf", tmp_path / "b.blf")]
    assert logged[0] == logged[1]
    assert (tmp_path / "a.blf").read_bytes() == (tmp_path / "b.blf").read_bytes()


def run_states(frames):
    """The run state of every status frame an ECU accepts, in order, and that ECU."""
    ecu, states = EcuCodec(MATRIX), []
    for msg in frames:
        if ecu.receive(msg, 0.0) and ecu.receiver.last_message == "EPC_Status":
            states.append(ecu.status["run_state"])
    return states, ecu


def test_a_run_that_ends_says_stopped_in_sealed_status_frames_sent_and_logged_last(request, tmp_path):
    b = Bench(request.node.name, log=tmp_path / "run.blf")
    try:
        summary = b.emulator.run(0.25)
        on_bus = []
        while (msg := b.bus.recv(timeout=0)) is not None:
            on_bus.append(msg)
    finally:
        b.close()
    names = [b.emulator.codec.message_of(m) for m in on_bus]
    assert names[-2:] == ["EPC_Status", "EPC_Diag"]
    states, ecu = run_states(on_bus)
    assert states == ["Running"] * (len(states) - 1) + ["Stopped"] and len(states) == 4
    assert ecu.protection_errors == 0  # counter and CRC in step with the cyclic frames before them
    assert ecu.status["sim_time"] == pytest.approx(0.25, abs=1e-3)
    logged = list(can.LogReader(tmp_path / "run.blf"))
    assert [(m.arbitration_id, bytes(m.data)) for m in logged] == [(m.arbitration_id, bytes(m.data)) for m in on_bus]
    assert not logged[-1].is_rx and len(logged) == sum(summary["frames_out"].values())
    assert summary["frames_out"]["EPC_Status"] == 4


@pytest.mark.parametrize("how, counted", [("closed", "dropped_while_down"), ("gone", "send_errors")])
def test_saying_stopped_on_a_bus_that_is_down_counts_the_frames_and_does_not_raise(request, how, counted):
    b = Bench(request.node.name)
    try:
        b.run(0.05, duties())
        sent = sum(b.emulator.frames_out.values())
        if how == "closed":
            b.emulator.link.close()  # the link knows: lost and not yet reopened
        else:
            b.emulator.link.bus.shutdown()  # the link does not know yet: the send itself fails
        b.emulator.close()
        assert b.emulator.link.counts[counted] == 2 and not b.emulator.link.up
        assert sum(b.emulator.frames_out.values()) == sent
    finally:
        b.close()


class HotSupplyShortedValve(SupplyDip):
    """Supply air at 3000 K through a big load valve whose power stage is shorted."""

    def start(self, stepper, codec, d):
        self.p = stepper.p

    def step(self, t, d):
        d[T_SUP] = 3000.0
        self.p[params.valve_index(INPUT_NAMES.index("md_bl"), params.PWS_MODE)] = params.PWS_SHORTED


def test_a_plant_leaving_its_domain_stops_the_run_with_the_diagnosis_and_closed_logs(request, tmp_path):
    b = Bench(request.node.name, scenario=HotSupplyShortedValve(), log=tmp_path / "run.blf")
    try:
        with pytest.raises(PlantDomainError, match="T_ch"):
            b.emulator.run(1.0)
        assert b.emulator.summary()["stopped_by"].startswith("PlantDomainError: plant left its physical domain")
        assert b.t < 0.5
        logged = list(can.LogReader(tmp_path / "run.blf"))
        assert len(logged) == sum(b.emulator.frames_out.values()) > 5
        states, _ = run_states(logged)
        assert states[-1] == "Fault"  # the ECU hears that the emulator died of its plant, not of a stop
    finally:
        b.close()


class SlowOnce(Stepper):
    """The real plant, with one advance that takes ``hold`` s of wall time."""

    def __init__(self, inner, at_call, hold):
        self.inner, self.at_call, self.hold = inner, at_call, hold
        self.calls = []  # wall time of every advance

    t = property(lambda self: self.inner.t)
    x = property(lambda self: self.inner.x)
    p = property(lambda self: self.inner.p)

    def advance(self, u, d, dt):
        self.calls.append(time.perf_counter())
        if len(self.calls) == self.at_call:
            time.sleep(self.hold)
        self.inner.advance(u, d, dt)

    def signals(self, u, d):
        return self.inner.signals(u, d)

    def reset(self, x0, t0=0.0):
        self.inner.reset(x0, t0)


@pytest.mark.wallclock
def test_an_overrun_is_counted_and_the_loop_skips_the_missed_periods_instead_of_bursting(request):
    period = 2e-3
    plant = SlowOnce(make_stepper("realtime", load_params(), initial_state("engaged")),
                     at_call=11, hold=4.5 * period)
    link = BusLink(lambda: can.Bus(interface="virtual", channel=request.node.name), lambda t, text: None)
    emulator = PeriodLoop(link, PlantCodec(MATRIX, seed=0), plant, RealTimeClock(period))
    summary = emulator.run(0.05)
    assert summary["overruns"] >= 1 and emulator.clock.skipped >= 4
    slow = plant.calls[plant.at_call - 1]
    after = [c for c in plant.calls if slow < c <= slow + 4.5 * period + 5 * period]
    # In the five periods after the slow one ends, a loop catching up would run the four missed
    # periods back to back as well (nine cycles); on the grid there are at most six.
    assert len(after) <= 6


def _freeze_counts_during_a_run(clock, channel: str) -> list[int]:
    link = BusLink(lambda: can.Bus(interface="virtual", channel=channel), lambda t, text: None)
    stepper = make_stepper("realtime", load_params(), initial_state("engaged"))
    loop = PeriodLoop(link, PlantCodec(MATRIX, seed=0), stepper, clock)
    seen = []
    loop.observers.append(lambda loop: seen.append(gc.get_freeze_count()))
    loop.run(0.005)
    return seen


@pytest.mark.parametrize("clock", [RealTimeClock, VirtualClock])
def test_a_run_freezes_what_lives_before_it_so_full_collections_do_not_walk_it(request, clock):
    """A full collection during a run walks every tracked object while holding the interpreter
    (about 100 ms after the start-up's 200,000, as much CPU as a 2 s closed-loop run): what
    lives before the run starts is frozen for it, and given back to the collector after it."""
    assert gc.get_freeze_count() == 0, "the test process has frozen objects of its own"
    before = [[k] for k in range(1000)]  # tracked objects alive when the run starts
    during = _freeze_counts_during_a_run(clock(PERIOD), request.node.name)
    assert len(during) == 5 and min(during) >= len(before)
    assert gc.get_freeze_count() == 0  # thawed: its garbage can be collected


@pytest.mark.parametrize("clock", [RealTimeClock, VirtualClock])
def test_a_run_leaves_a_heap_frozen_for_good_as_it_was(request, monkeypatch, clock):
    """A campaign's pool worker freezes what it inherited, for good: a run must not thaw it."""
    monkeypatch.setattr(loop_module, "FROZEN", loop_module._FrozenHeap())
    kept = [[k] for k in range(1000)]  # frozen, and alive throughout: thawed, the count drops to 0
    loop_module.FROZEN.for_good()
    try:
        assert min(_freeze_counts_during_a_run(clock(PERIOD), request.node.name)) >= len(kept)
        assert gc.get_freeze_count() >= len(kept)
    finally:
        gc.unfreeze()
