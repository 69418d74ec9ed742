import math

import numpy as np
import pytest

from epc_hil.errors import ConfigError, PlantDomainError
from epc_hil.plant import params as P
from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.params import load_params
from epc_hil.plant.state import D_NOMINAL, I, P_CH, U_SUP
from epc_hil.solver.realtime import VALVE_STEP, RealTimeStepper

PARAMS = load_params()
OFF = np.zeros(4)


def stepper(x0="engaged"):
    return RealTimeStepper(PARAMS, INITIAL_STATES[x0])


def run(s, u, seconds, dt=1e-3, d=D_NOMINAL):
    u, d = np.asarray(u, float), d.copy()
    for _ in range(int(round(seconds / dt))):
        s.advance(u, d, dt)


@pytest.mark.parametrize("dt", [0.5e-3, 1e-3, 2.5e-3, 10e-3])
def test_each_advance_moves_time_by_exactly_its_period_in_substeps_no_longer_than_the_valve_step(dt):
    s = stepper()
    run(s, [1.0, 0.0, 0.0, 0.0], 20 * dt, dt)
    assert s.t == pytest.approx(20 * dt, rel=1e-12)
    n_gas, n_valve = s.substeps(dt)
    assert dt / n_valve <= VALVE_STEP * (1 + 1e-9) and n_valve % (2 * n_gas) == 0
    assert np.all(np.isfinite(s.x))


def test_held_valve_settles_at_supply_over_coil_and_switch_resistance():
    s = stepper()
    run(s, [1.0, 1.0, 0.0, 0.0], 0.3)
    for k in (0, 1):
        R = s.p[P.valve_index(k, P.R)] + s.p[P.R_DS]
        assert s.x[3 * k + I] == pytest.approx(D_NOMINAL[U_SUP] / R, rel=1e-6)


def test_half_duty_gives_half_the_steady_current():
    s = stepper()
    run(s, [0.5, 0.0, 0.0, 0.0], 0.3)
    R = s.p[P.valve_index(0, P.R)] + s.p[P.R_DS]
    assert s.x[I] == pytest.approx(0.5 * D_NOMINAL[U_SUP] / R, rel=1e-6)


def test_a_switched_off_valve_ends_at_zero_current_never_below():
    s = stepper()
    run(s, [1.0, 1.0, 1.0, 1.0], 0.1)
    currents = []
    for _ in range(60):
        s.advance(OFF, D_NOMINAL.copy(), 1e-3)
        currents.append(s.x[[0, 3, 6, 9]].copy())
    currents = np.array(currents)
    assert currents.min() == 0.0
    assert np.all(currents[-1] == 0.0)


def test_a_fault_written_into_p_acts_from_the_next_period():
    closed, blocked = stepper(), stepper()
    run(closed, OFF, 0.2)
    blocked.p[P.valve_index(0, P.ALPHA)] = 0.0  # the small load valve blocked
    run(blocked, [1.0, 0.0, 0.0, 0.0], 0.2)
    assert blocked.x[P_CH] == pytest.approx(closed.x[P_CH], abs=1.0)  # only the wall's heat
    blocked.p[P.valve_index(0, P.ALPHA)] = PARAMS.p[P.valve_index(0, P.ALPHA)]
    run(blocked, [1.0, 0.0, 0.0, 0.0], 0.05)
    assert blocked.x[P_CH] > closed.x[P_CH] + 0.2e5


def test_assigning_x_or_p_copies_into_the_live_vectors():
    s = stepper()
    live_x, live_p = s.x, s.p
    s.x = INITIAL_STATES["disengaged"]
    s.p = PARAMS.p
    assert s.x is live_x and s.p is live_p
    assert np.array_equal(s.x, INITIAL_STATES["disengaged"])


@pytest.mark.parametrize("u, d, name", [
    ([math.nan, 0.0, 0.0, 0.0], D_NOMINAL, "md_sl"),
    ([0.0, 0.0, 1.5, 0.0], D_NOMINAL, "md_se"),
    ([0.0] * 4, np.array([24.0, -1.0, 293.0, 1e5, 293.0]), "p_sup"),
    ([0.0] * 4, np.array([24.0, 9.5e5, 293.0, 1e5, math.inf]), "T_amb"),
])
def test_inputs_without_physical_sense_are_refused_by_name_and_leave_the_state(u, d, name):
    s = stepper()
    before = s.x.copy()
    with pytest.raises(ConfigError, match=name):
        s.advance(np.array(u), d.copy(), 1e-3)
    assert np.array_equal(s.x, before) and s.t == 0.0


def test_a_plant_leaving_its_domain_stops_naming_the_state_and_the_time():
    s = stepper()
    hot_supply = np.array([24.0, 9.5e5, 1500.0, 1e5, 293.0])  # a valid input the chamber cannot hold
    with pytest.raises(PlantDomainError) as caught:
        run(s, [1.0, 1.0, 0.0, 0.0], 1.0, d=hot_supply)
    assert caught.value.state == "T_ch" and 0.0 < caught.value.t < 1.0


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.inf, math.nan])
def test_a_period_that_is_not_a_positive_time_is_refused(dt):
    with pytest.raises(ValueError, match="period"):
        stepper().advance(OFF, D_NOMINAL.copy(), dt)


def test_an_initial_state_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError, match="16 states"):
        RealTimeStepper(PARAMS, np.zeros(15))


def test_a_shorted_power_stage_drives_a_valve_that_was_resting_closed():
    s = stepper()
    run(s, OFF, 0.1)
    s.p[P.valve_index(2, P.PWS_MODE)] = P.PWS_SHORTED
    run(s, OFF, 0.2)
    R = s.p[P.valve_index(2, P.R)] + s.p[P.R_DS]
    assert s.x[6 + I] == pytest.approx(D_NOMINAL[U_SUP] / R, rel=1e-6)


def test_assigning_the_state_sets_resting_valves_moving_again():
    s = stepper()
    run(s, OFF, 0.1)
    x = s.x.copy()
    x[2] = s.p[P.valve_index(0, P.X_LIM2)]  # the small load valve thrown open, unpowered
    s.x = x
    run(s, OFF, 0.1)
    assert s.x[2] < 0.0  # its spring has put it back on the seat


def test_subnormal_states_are_flushed_to_zero():
    s = stepper()
    run(s, OFF, 0.1)  # closed valves settled on their seats
    x = s.x.copy()
    x[1] = x[4] = 1e-310  # armature velocities decayed below the normal floats
    s.x = x
    s.advance(OFF, D_NOMINAL.copy(), 1e-3)
    assert s.x[1] == 0.0 and s.x[4] == 0.0


def test_inputs_of_any_form_give_the_same_periods_and_arrays_changed_in_place_are_read_anew():
    # The same inputs as float64 vectors (kept, through the compiled entry points), as lists,
    # as strided views and as integers (both through numba's dispatch); the kept arrays are
    # written in place between periods, as the loop's d and a scenario's faults write it.
    duties = [[1, 0, 1, 0]] * 30 + [[0, 1, 1, 0]] * 30 + [[0, 0, 0, 1]] * 30
    supply = [D_NOMINAL[U_SUP]] * 40 + [0.6 * D_NOMINAL[U_SUP]] * 50
    results = []
    for form in ("kept", "list", "strided", "int"):
        s = stepper()
        u_kept, d_kept = np.zeros(4), D_NOMINAL.copy()
        trace = []
        for duty, u_sup in zip(duties, supply):
            d = D_NOMINAL.copy()
            d[U_SUP] = u_sup
            if form == "kept":
                u_kept[:], d_kept[:] = duty, d
                u, d = u_kept, d_kept
            elif form == "list":
                u, d = list(map(float, duty)), d.tolist()
            elif form == "strided":
                u, d = np.repeat(np.asarray(duty, float), 2)[::2], np.repeat(d, 2)[::2]
            else:
                u = np.asarray(duty)
            signals = s.signals(u, d).copy()
            s.advance(u, d, 1e-3)
            trace.append(np.concatenate([signals, s.x]))
        results.append(np.array(trace))
    for other in results[1:]:
        assert np.array_equal(other, results[0])


def test_each_signal_vector_is_one_of_its_own():
    s = stepper()
    u, d = np.array([1.0, 0.0, 0.0, 0.0]), D_NOMINAL.copy()
    kept = []
    for _ in range(600):  # over more than one block of rows
        kept.append((s.signals(u, d), s.signals(u, d).copy()))
        s.advance(u, d, 1e-3)
    assert all(np.array_equal(signals, copy) for signals, copy in kept)
    assert len({id(signals) for signals, _ in kept}) == len(kept)
