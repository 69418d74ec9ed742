"""The reference ECU's logic on its own: valve choice, peak and hold, the shift sequence, the
fault watch, the program file, and what its node hands it of each frame."""

import itertools

import numpy as np
import pytest

from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.ecu.control import BE, BL, SE, SL, ControlParams, PositionController
from epc_hil.ecu.controller import ClutchEcu
from epc_hil.ecu.node import EcuNode
from epc_hil.ecu.program import Step, load_program
from epc_hil.ecu.shift import GearShift, ShiftParams
from epc_hil.ecu.watch import FaultWatch, WatchParams
from epc_hil.errors import ConfigError
from epc_hil.plant.state import N_SIGNALS, SIGNAL_NAMES

MM = 1e-3


def test_load_and_exhaust_valves_are_never_open_together():
    tracker = PositionController()
    for x_set, x_pst, v in itertools.product(
        np.linspace(0, 22, 23) * MM, np.linspace(0, 22, 45) * MM, (-0.3, 0.0, 0.3)
    ):
        tracker.v_est = v
        open_ = tracker.valves_for(0.0, x_set, x_pst)
        assert not ((open_[SL] or open_[BL]) and (open_[SE] or open_[BE]))  # IC1


def test_small_valve_for_fine_moves_big_as_well_for_fast_ones():
    tracker = PositionController(ControlParams(band_big=2.5 * MM))
    assert list(tracker.valves_for(0.0, 10 * MM, 9 * MM)) == [True, False, False, False]
    assert list(tracker.valves_for(0.0, 10 * MM, 5 * MM)) == [True, True, False, False]
    assert list(tracker.valves_for(0.0, 10 * MM, 11 * MM)) == [False, False, True, False]
    assert list(tracker.valves_for(0.0, 10 * MM, 16 * MM)) == [False, False, True, True]


def test_big_valve_has_hysteresis_so_a_lagging_piston_does_not_chatter_it():
    tracker = PositionController(ControlParams(band_big=1 * MM, band_big_off=0.3 * MM))
    assert not tracker.valves_for(0.0, 10 * MM, 10.8 * MM)[BE]  # 0.8 mm: the small valve alone
    assert tracker.valves_for(0.0, 10 * MM, 11.2 * MM)[BE]  # beyond 1 mm: the big one as well
    assert tracker.valves_for(0.0, 10 * MM, 10.5 * MM)[BE]  # stays open down to 0.3 mm
    assert list(tracker.valves_for(0.0, 10 * MM, 10.25 * MM)) == [False, False, True, False]
    assert not tracker.valves_for(0.0, 10 * MM, 10.8 * MM)[BE]  # closed: 1 mm again to reopen
    tracker.valves_for(0.0, 10 * MM, 11.2 * MM)
    assert list(tracker.valves_for(0.0, 10 * MM, 9.5 * MM)) == [True, False, False, False]  # reversal


def test_a_piston_behind_a_moving_set_point_keeps_its_small_valve_open_inside_the_band():
    tracker = PositionController(ControlParams(band_stop=0.2 * MM, band_start=0.5 * MM))
    for k in range(5):  # the set-point moves in at 12 mm/s, the piston 0.1 mm behind it
        x_set = 6 * MM - 0.012 * k * 0.005
        open_ = tracker.valves_for(k * 0.005, x_set, x_set + 0.1 * MM)
    assert list(open_) == [False, False, True, False]
    assert not tracker.valves_for(0.025, x_set - 0.06 * MM, x_set - 0.1 * MM).any()  # ahead of it: wait
    assert not tracker.valves_for(0.030, x_set, x_set + 0.1 * MM).any()  # stopped set-point: the band


def test_dead_band_has_hysteresis_so_a_held_piston_does_not_chatter():
    p = ControlParams(band_stop=0.25 * MM, band_start=0.6 * MM)
    tracker = PositionController(p)
    assert not tracker.valves_for(0.0, 10 * MM, 9.5 * MM).any()  # held: 0.5 mm is inside band_start
    assert tracker.valves_for(0.0, 10 * MM, 9.3 * MM).any()  # 0.7 mm starts it
    assert tracker.valves_for(0.0, 10 * MM, 9.7 * MM).any()  # moving: 0.3 mm is outside band_stop
    assert not tracker.valves_for(0.0, 10 * MM, 9.8 * MM).any()


def test_a_moving_piston_is_stopped_early_by_the_lead_prediction():
    tracker = PositionController(ControlParams(t_lead=0.02))
    for k in range(50):  # 0.1 m/s outwards, sampled every ms
        tracker.observe(k * 1e-3, 5 * MM + 0.1 * k * 1e-3)
    assert tracker.v_est == pytest.approx(0.1, rel=0.01)
    x_now = 5 * MM + 0.1 * 49e-3
    assert not tracker.valves_for(0.05, x_now + 1.5 * MM, x_now)[[SL, BL]].any()  # 2 mm predicted


def test_a_piston_that_does_not_move_with_the_small_valve_open_gets_the_big_one_too():
    tracker = PositionController(ControlParams(t_breakaway=0.05, v_still=2e-3, band_big=1 * MM))
    for k in range(11):  # 0.7 mm to go, held by friction: nothing moves for 50 ms
        tracker.observe(k * 0.005, 10 * MM)
        open_ = tracker.valves_for(k * 0.005, 9.3 * MM, 10 * MM)
        assert open_[SE] and open_[BE] == (k * 0.005 >= 0.05)
    for k in range(11, 20):  # broken away at 20 mm/s: the small valve alone again
        tracker.observe(k * 0.005, 10 * MM - 0.02 * (k - 10) * 0.005)
    assert list(tracker.valves_for(0.1, 9.3 * MM, 9.9 * MM)) == [False, False, True, False]


def test_open_valve_gets_pull_in_duty_then_hold_duty_compensated_for_supply_voltage():
    p = ControlParams(md_peak=1.0, t_peak=0.02, md_hold=0.6)
    tracker = PositionController(p)
    open_ = np.array([True, False, False, False])
    assert tracker.duties(0.0, open_, U_sup=24.0)[SL] == 1.0
    assert tracker.duties(0.019, open_, U_sup=24.0)[SL] == 1.0
    assert tracker.duties(0.021, open_, U_sup=24.0)[SL] == pytest.approx(0.6)
    assert tracker.duties(0.03, open_, U_sup=18.0)[SL] == pytest.approx(0.8)
    assert tracker.duties(0.04, open_, U_sup=12.0)[SL] == 1.0  # capped at md_peak
    assert list(tracker.duties(0.05, np.zeros(4, dtype=bool), U_sup=24.0)) == [0, 0, 0, 0]
    assert tracker.duties(0.06, open_, U_sup=24.0)[SL] == 1.0  # reopened: pull in again


def test_shift_runs_its_phases_in_order_on_the_positions_it_reaches():
    p = ShiftParams(x_open=18 * MM, x_kiss=6 * MM, t_hold=0.3, t_slow=0.4)
    shift = GearShift(p, t0=0.0)
    assert shift.target(0.0, 0.0, 1e5) == p.x_open
    assert shift.target(0.1, 17.5 * MM, 5e5) == p.x_open and shift.phase == "hold"
    assert shift.target(0.39, 18 * MM, 5e5) == p.x_open and shift.phase == "hold"
    assert shift.target(0.41, 18 * MM, 5e5) == p.x_kiss and shift.phase == "engage-fast"
    assert shift.target(0.5, 6.2 * MM, 3e5) == pytest.approx(p.x_kiss)
    assert shift.phase == "engage-slow"
    assert shift.target(0.7, 4 * MM, 2e5) == pytest.approx(p.x_kiss / 2)
    assert shift.target(0.95, 0.2 * MM, 1.5e5) is None and shift.phase == "vent"
    assert not shift.done
    shift.target(1.0, 0.0, 1.1e5)
    assert shift.done and shift.done_at == 1.0


def test_sensor_silence_beyond_the_timeout_is_a_fault():
    watch = FaultWatch(WatchParams(t_timeout=0.05), t0=0.0)
    watch.sensors(0.01, {"p_ch": 1e5, "x_pst": 0.0})
    watch.tick(0.06)
    assert watch.fault is None
    watch.sensors(0.07, {"x_pst": 0.0})  # position keeps coming, pressure does not
    watch.tick(0.0611)
    assert watch.fault.kind == "sensor-timeout" and "p_ch" in watch.fault.detail


def test_consecutive_protection_errors_make_a_fault_an_isolated_one_does_not():
    watch = FaultWatch(WatchParams(n_protection=3), t0=0.0)
    for t in (0.01, 0.03):
        watch.protection_error(t, "EPC_Pressure", "crc")
        watch.protection_error(t, "EPC_Pressure", "crc")
        watch.sensors(t + 0.01, {"p_ch": 2e5}, "EPC_Pressure")
    assert watch.fault is None
    for t in (0.05, 0.06, 0.07):
        watch.protection_error(t, "EPC_Pressure", "counter")
    assert watch.fault.kind == "protection" and watch.fault.t == 0.07


@pytest.mark.parametrize("values", [{"p_ch": 0.0}, {"p_ch": 15e5}, {"p_ch": 10e5, "p_sup": 8e5}])
def test_implausible_pressure_is_a_fault(values):
    watch = FaultWatch(WatchParams(), t0=0.0)
    watch.sensors(0.01, values)
    assert watch.fault.kind == "implausible-pressure"


@pytest.mark.parametrize("first, second", [("EPC_Chamber", "EPC_Supply"), ("EPC_Supply", "EPC_Chamber")])
def test_chamber_pressure_is_compared_with_the_supply_of_the_same_instant_from_another_frame(first, second):
    frames = {"EPC_Chamber": {"p_ch": 10e5, "x_pst": 5 * MM}, "EPC_Supply": {"p_sup": 8e5, "U_sup": 24.0}}
    watch = FaultWatch(WatchParams(), t0=0.0)
    watch.sensors(0.01, frames[first], first)
    watch.sensors(0.011, frames[second], second)  # the next instant: not compared
    assert watch.fault is None
    watch.sensors(0.011, frames[first], first)
    assert watch.fault.kind == "implausible-pressure" and watch.fault.t == 0.011
    assert "supply p_sup = 800000 Pa" in watch.fault.detail


def test_fault_de_energises_every_valve_and_is_reported_once():
    ecu = ClutchEcu([Step(0.0, 10 * MM)])
    ecu.sensors(0.0, {"p_ch": 1e5, "x_pst": 0.0})
    assert ecu.step(0.001).any()  # moving out towards 10 mm
    ecu.sensors(0.002, {"p_ch": 0.0, "x_pst": 0.5 * MM})  # pressure sensor shorted to ground
    for t in (0.003, 0.004):
        assert not ecu.step(t).any()
    assert ecu.phase == "fault" and ecu.fault.kind == "implausible-pressure"
    assert sum("FAULT" in n.text for n in ecu.notices) == 1


def test_program_file_gives_steps_and_shift_parameters_in_si(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[shift]\nx_kiss_mm = 5\nt_hold = 0.2\n"
                 "[[step]]\nat = 0.1\nsetpoint_mm = 12.5\n[[step]]\nat = 1\nshift = true\n")
    steps, shift = load_program(f)
    assert steps == [Step(0.1, 0.0125), Step(1.0)]
    assert shift.x_kiss == pytest.approx(0.005) and shift.t_hold == 0.2


@pytest.mark.parametrize("text, names", [
    ("[[step]]\nsetpoint_mm = 1\n", "step[0].at"),
    ("[[step]]\nat = 0\nsetpoint_mm = 1\nshift = true\n", "step[0]"),
    ("[[step]]\nat = 0\nsetpoint_mm = 'x'\n", "step[0].setpoint_mm"),
    ("[shift]\nx_kiss = 5\n[[step]]\nat = 0\nshift = true\n", "shift.x_kiss"),
    ("[shift]\nx_kiss_mm = 30\n[[step]]\nat = 0\nshift = true\n", "x_kiss < x_open"),
    ("stp = 1\n", "'stp'"),
])
def test_bad_program_is_an_error_naming_file_and_key(tmp_path, text, names):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_program(f)
    assert str(f) in str(err.value) and names in str(err.value)


def test_a_signal_that_never_comes_is_a_fault_after_the_start_up_time():
    watch = FaultWatch(WatchParams(t_timeout=0.05, t_startup=1.0), t0=0.0)
    watch.sensors(0.5, {"x_pst": 0.0})
    watch.tick(0.54)
    watch.tick(0.99)
    assert watch.fault is not None and "x_pst" in watch.fault.detail  # came once, then silent
    watch = FaultWatch(WatchParams(t_timeout=0.05, t_startup=1.0), t0=0.0)
    for k in range(100):
        watch.sensors(k * 0.01, {"x_pst": 0.0})
        watch.tick(k * 0.01)
    assert watch.fault is None  # p_ch not seen yet, start-up time not over
    watch.tick(1.01)
    assert watch.fault.kind == "sensor-timeout" and "p_ch" in watch.fault.detail


@pytest.fixture(scope="module")
def springs():
    from epc_hil.ecu.characteristic import Characteristic
    from epc_hil.plant.params import CLUTCH_SPRINGS, LINEAR_TABLE, load_params

    return Characteristic.of(load_params(load_curve=CLUTCH_SPRINGS)), Characteristic.of(load_params(load_curve=LINEAR_TABLE))


def test_the_characteristic_says_where_a_piston_with_closed_valves_comes_to_rest(springs):
    degressive, linear = springs
    travel = []
    for c in springs:
        p_in, p_out = c.band(10 * MM)
        assert p_in < p_out and c.rest(10 * MM, 0.5 * (p_in + p_out)) == 10 * MM  # friction holds it
        assert c.rest(10 * MM, p_in - 0.05e5) < 10 * MM < c.rest(10 * MM, p_out + 0.05e5)
        travel.append(c.rest(10 * MM, p_out + 0.05e5) - 10 * MM)
    # 50 mbar past the friction band at 10 mm: on the springs' falling branch the load gives way
    # under the piston, and only the gas's expansion stops it, twice as far on as on the table.
    assert travel[0] > 2 * travel[1]
    # The pressure that holds the load's maximum (5.2 mm) does not carry a piston there from
    # 3 mm: the air expands on the way; the pressure to go says how much more does, to 12 mm.
    _, p_max = degressive.band(5.2 * MM)
    assert 3 * MM < degressive.rest(3 * MM, p_max) < 5.2 * MM
    more = degressive.to_go(3 * MM, p_max, 12 * MM)
    assert degressive.rest(3 * MM, p_max + more + 100.0) == pytest.approx(12 * MM, abs=0.05 * MM)


def _rest_by_arrays(c, x, p_ch):
    """Where the piston comes to rest, by whole-table array expressions (numpy's arithmetic)."""
    F = float(np.interp(x, c.x, c.F_net))
    p_in, p_out = c.p_amb + F / (c.A * (1 + c.mu)), c.p_amb + F / (c.A * (1 - c.mu))
    if p_in <= p_ch <= p_out:
        return x
    force = ((p_ch * (c.V_d + c.A * x) ** c.kappa) * (c.V_d + c.A * c.x) ** -c.kappa - c.p_amb) * c.A
    if p_ch > p_out:
        f, step = force * (1 - c.mu) - c.F_net, 1
        k = np.flatnonzero((c.x > x) & (f <= 0))[:1]
    else:
        f, step = c.F_net - force * (1 + c.mu), -1
        k = np.flatnonzero((c.x < x) & (f <= 0))[-1:]
    if not k.size:
        return float(c.x[-1] if step > 0 else c.x[0])
    k = k[0]
    j = k - step
    if not 0 <= j < len(f) or f[j] <= 0:
        return float(c.x[k])
    return float(c.x[j] + (c.x[k] - c.x[j]) * f[j] / (f[j] - f[k]))


def _to_go_by_arrays(c, x, p_ch, x_set):
    lo, hi = sorted((x, x_set))
    path = (c.x >= lo) & (c.x <= hi)
    mu = c.mu if x_set > x else -c.mu
    edge = c.p_amb + c.F_net / (c.A * (1 - mu))
    at_x = edge[path] / (c.V_d + c.A * c.x[path]) ** -c.kappa * (c.V_d + c.A * x) ** -c.kappa
    if not at_x.size:
        return 0.0
    return max(0.0, at_x.max() - p_ch) if x_set > x else min(0.0, at_x.min() - p_ch)


def test_the_compiled_walks_along_the_table_agree_to_the_bit_with_array_expressions(springs):
    # The controller's outputs are pinned (tests/test_closed_loop_digest.py): the compiled walks
    # must round as numpy's array expressions do, at and between the table's points, beyond
    # its ends, at the band's edges and off them.
    rng = np.random.default_rng(7)
    for c in springs:
        xs = np.concatenate([c.x, c.x + 1e-9, rng.uniform(-1 * MM, c.x[-1] + 1 * MM, 400)])
        for x in map(float, xs):
            F = float(np.interp(x, c.x, c.F_net))
            p_in, p_out = c.p_amb + F / (c.A * (1 + c.mu)), c.p_amb + F / (c.A * (1 - c.mu))
            assert c.band(x) == (p_in, p_out)
            for p_ch in (p_in, p_out, p_in - 1.0, p_out + 1.0, *rng.uniform(p_in - 2e5, p_out + 2e5, 3)):
                assert c.rest(x, p_ch) == _rest_by_arrays(c, x, p_ch)
                x_set = float(rng.uniform(-1 * MM, c.x[-1] + 1 * MM))
                assert c.to_go(x, p_ch, x_set) == _to_go_by_arrays(c, x, p_ch, x_set)


def test_the_pressure_to_go_for_a_reversal_is_the_friction_band(springs):
    degressive, _ = springs
    p_in, p_out = degressive.band(15 * MM)
    back = degressive.to_go(15 * MM, p_out, 14 * MM)
    assert back == pytest.approx(p_in - p_out, rel=0.2)
    # From the band's top on the falling branch, a millimetre on out takes little more air.
    assert 0 < degressive.to_go(15 * MM, p_out, 16 * MM) < 0.2 * abs(back)


def test_with_the_characteristic_a_piston_headed_past_the_set_point_is_vented_early(springs):
    degressive, _ = springs
    tracker = PositionController(ControlParams(band_brake=1 * MM), degressive)
    _, p_out = degressive.band(8 * MM)
    p_ch = p_out + 0.3e5
    for k in range(20):  # moving out at 0.1 m/s with the valves closed, the chamber above the band
        tracker.observe(k * 1e-3, 6 * MM + 0.1 * k * 1e-3)
        tracker.observe_pressure(k * 1e-3, p_ch)
    x_now = 6 * MM + 0.1 * 19e-3
    assert tracker.ahead(0.02, x_now, p_ch) > 9.5 * MM  # it comes to rest 1.6 mm on
    assert not tracker.valves_for(0.02, 9.0 * MM, x_now, p_ch).any()  # 0.6 mm too far: just closed
    open_ = tracker.valves_for(0.021, 8.5 * MM, x_now, p_ch)  # 1.1 mm too far: vented, still short of it
    assert open_[SE] and not open_[[SL, BL]].any()


def test_a_piston_held_short_of_the_predicted_rest_shows_more_friction_than_calibrated(springs):
    degressive, _ = springs
    tracker = PositionController(ControlParams(), degressive)
    _, p_out = degressive.band(13 * MM)
    p_ch = p_out + 0.1e5  # by the calibration's friction, a piston here moves on out
    x_set = degressive.rest(13 * MM, p_ch)  # the set-point: where the prediction says it stops
    assert x_set > 13.8 * MM
    tracker.duties(0.0, np.ones(4, dtype=bool))  # the valves were open until t = 0
    steps = [k * 1e-3 for k in range(100)]
    verdicts = []
    for t in steps:  # it stands still at 13 mm, every valve closed: more friction holds it
        tracker.observe(t, 13 * MM)
        tracker.observe_pressure(t, p_ch)
        verdicts.append(tracker.valves_for(t, x_set, 13 * MM, p_ch)[SL])
    # While the air could still flow and for t_breakaway after, the prediction stands (nothing
    # to open); then the piston at rest disproves it, and the
    # friction that holds it is taken: the error is at its position again, the load valve opens.
    p = ControlParams()
    settled = int(round((p.t_flow + p.t_breakaway) / 1e-3))
    assert not any(verdicts[:settled - 1]) and all(verdicts[settled + 1:])
    assert tracker.clutch.mu > degressive.mu
    p_in, p_high = tracker.clutch.band(13 * MM)
    assert p_high == pytest.approx(p_ch)
    # A reading no friction explains (held against more than MU_MAX) changes nothing.
    assert degressive.holding(13 * MM, 5 * p_ch) is degressive


def test_one_compiled_command_is_the_valve_choice_then_its_duties(springs):
    degressive, _ = springs
    rng = np.random.default_rng(3)
    one, two = (PositionController(ControlParams(), degressive) for _ in range(2))
    opened = 0
    for k in range(400):  # a wandering piston and set-point, the chamber pressure around the band
        t = k * 0.005
        x_set = float(8 * MM + 6 * MM * np.sin(k / 30))
        x_pst = float(8 * MM + 6 * MM * np.sin((k - 3) / 30) + rng.normal(0, 0.2 * MM))  # lagging behind
        p_ch = float(np.mean(degressive.band(x_pst)) + rng.normal(0, 0.3e5))
        for tracker in (one, two):
            tracker.observe(t, x_pst)
            tracker.observe_pressure(t, p_ch)
        md = one.command(t, x_set, x_pst, p_ch, 22.0)
        assert md.tolist() == two.duties(t, two.valves_for(t, x_set, x_pst, p_ch), 22.0).tolist()
        assert one._s.tobytes() == two._s.tobytes() and one.clutch.mu == two.clutch.mu
        opened += md.any()
    assert 50 < opened < 350, opened  # both valve choices and closed valves were compared


class _Listening(ClutchEcu):
    """A ClutchEcu that keeps a copy of every sensor frame's values it is handed."""

    def __init__(self):
        super().__init__([])
        self.heard = []

    def sensors(self, t, values, message=""):
        self.heard.append((message, dict(values)))
        super().sensors(t, values, message)


def test_node_hands_the_ecu_each_frames_values_whether_they_repeat_the_last_or_not():
    plant, twin, ecu = PlantCodec(), EcuCodec(), _Listening()
    node = EcuNode(None, ecu, EcuCodec())
    one, other = np.linspace(1.0, 2.0, N_SIGNALS), np.linspace(1.5, 2.5, N_SIGNALS)
    for s, p_ch, x_pst in ((one, 2e5, 3 * MM), (other, 5e5, 9 * MM)):
        s[SIGNAL_NAMES.index("p_ch")], s[SIGNAL_NAMES.index("x_pst")] = p_ch, x_pst
    expected = []
    for period in range(60):
        s = other if period % 20 >= 10 else one  # ten periods of values that repeat, then others
        for frame in plant.frames_due(period * 1e-3, s, {"run_state": 1}):
            node.receive(period * 1e-3, frame)
            box, values = twin.take(frame, period * 1e-3)
            expected.append((box.message.name, {SIGNAL_NAMES[slot]: v for v, slot in zip(values, twin.slots[box.message.name])
                                                if isinstance(slot, int)}))
    assert ecu.heard == expected
    assert len({tuple(values.values()) for message, values in expected if message == "EPC_Chamber"}) == 2
    assert ecu.seen == {name: v for _, values in expected for name, v in values.items()}
