import itertools

import numpy as np
import pytest

from epc_hil.errors import ConfigError, PlantDomainError
from epc_hil.plant.cases import CASES, INITIAL_STATES
from epc_hil.plant.model import chamber_temperature
from epc_hil.plant.params import load_params
from epc_hil.plant.profile import Profile
from epc_hil.plant.state import D_DOMAIN_HI, D_DOMAIN_LO, D_NOMINAL, M_CH, P_CH, P_SUP, U_SUP, X_PST
from epc_hil.solver import reference
from epc_hil.solver.reference import IntegratorError, ReferenceStepper
from epc_hil.solver.simulate import simulate
from epc_hil.trace import error_measure


@pytest.fixture(scope="module")
def params():
    return load_params()


def _converged(params, name, t_end):
    case = CASES[name]
    runs = [simulate(ReferenceStepper(params, case.x0, rtol=rtol), case.profile, t_end, 1e-4)
            for rtol in (1e-8, 1e-10)]
    return error_measure(runs[1], runs[0]).partial


def test_tighter_tolerance_changes_the_valve_opening_by_less_than_1e_4(params):
    assert _converged(params, "disengage-both", 0.1) < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_every_case_converges_to_1e_4_in_the_eq_83_measure(params, name):
    assert _converged(params, name, CASES[name].t_end) < 1e-4


def test_many_short_advances_end_where_one_long_advance_does(params):
    u = np.array([0.0, 1.0, 0.0, 0.0])
    one = ReferenceStepper(params, INITIAL_STATES["engaged"])
    one.advance(u, D_NOMINAL, 0.1)
    many = ReferenceStepper(params, INITIAL_STATES["engaged"])
    for _ in range(100):
        many.advance(u, D_NOMINAL, 1e-3)
    assert many.t == pytest.approx(0.1)
    assert np.allclose(many.x, one.x, rtol=1e-6, atol=1e-9 * np.abs(one.x).max())


def test_switched_off_current_reaches_zero_and_stays_there(params):
    stepper = ReferenceStepper(params, INITIAL_STATES["engaged"])
    stepper.advance(np.array([1.0, 0, 0, 0]), D_NOMINAL, 0.1)
    currents = []
    for _ in range(50):
        stepper.advance(np.zeros(4), D_NOMINAL, 1e-3)
        currents.append(stepper.x[0])
    assert min(currents) >= 0.0 and currents[-1] == 0.0


def test_the_rest_against_the_stop_takes_few_steps(params, monkeypatch):
    """At rest (80) the warming gas presses the piston into its stop with static friction at its
    maximum, a few nm/s from the kink where it saturates: the friction branch held for the
    segment, Newton does not cross that kink and the steps grow: 111 steps for this second, 69
    of them in the first millisecond's settling into the stop (5616 with the kink unmarked,
    each step halved three times)."""
    steps = []
    step = ReferenceStepper._step
    monkeypatch.setattr(ReferenceStepper, "_step", lambda self, t: steps.append(t) or step(self, t))
    stepper = ReferenceStepper(params, INITIAL_STATES["engaged"])
    stepper.advance(np.zeros(4), D_NOMINAL, 1.0)
    assert len(steps) < 200
    assert stepper.x[X_PST] == pytest.approx(-8.988e-6, abs=0.001e-6)  # 9 um into the stop's spring


def test_bad_input_to_advance_names_the_input(params):
    stepper = ReferenceStepper(params, INITIAL_STATES["engaged"])
    with pytest.raises(ConfigError, match="md_be"):
        stepper.advance(np.array([0, 0, 0, 1.5]), D_NOMINAL, 1e-3)
    with pytest.raises(ConfigError, match="T_amb"):
        stepper.advance(np.zeros(4), np.array([24.0, 9.5e5, 293.0, 1e5, 0.0]), 1e-3)


def test_a_failing_integrator_stops_with_a_diagnosis(params, monkeypatch):
    class Failing(reference.Radau):
        def _step_impl(self):
            return False, "step size collapsed"

    monkeypatch.setitem(reference.METHODS, "Radau", Failing)
    stepper = ReferenceStepper(params, INITIAL_STATES["engaged"])
    with pytest.raises(IntegratorError, match="failed at t = 0.000000 s: step size collapsed"):
        stepper.advance(np.zeros(4), D_NOMINAL, 1e-3)


def test_a_start_outside_the_domain_is_refused(params):
    x0 = INITIAL_STATES["engaged"].copy()
    x0[M_CH] = 0.0
    with pytest.raises(PlantDomainError, match="m_ch"):
        ReferenceStepper(params, x0)


def _random_sequence(seed, d):
    """Eight 50 ms segments of random duties, the forbidden load-and-exhaust overlap included."""
    rng = np.random.default_rng(seed)
    duties = rng.choice([0.0, 0.0, 0.5, 1.0], size=(8, 4))
    return Profile(np.arange(8) * 0.05, duties, np.tile(d, (8, 1)))


_CORNERS = [np.where(bits, D_DOMAIN_HI, D_DOMAIN_LO) for bits in itertools.product((0, 1), repeat=5)]
_LOW_SUPPLY = D_NOMINAL.copy()
_LOW_SUPPLY[[U_SUP, P_SUP]] = 12.0, 4e5
# Corners alternate between the two starts; all low and all high run in the fast suite.
_SWEEP = [pytest.param(("engaged", "disengaged")[n % 2], d, id=f"corner{n}",
                       marks=() if n in (0, 31) else pytest.mark.slow)
          for n, d in enumerate(_CORNERS)]
_SWEEP += [pytest.param(start, _LOW_SUPPLY, id=f"{start}-low-supply") for start in ("engaged", "disengaged")]


@pytest.mark.parametrize("start, d", _SWEEP)
def test_random_valve_sequences_keep_the_plant_physical(params, start, d):
    seed = int(abs(d).sum()) + len(start)
    trace = simulate(ReferenceStepper(params, INITIAL_STATES[start]), _random_sequence(seed, d), 0.4, 1e-3)
    assert np.isfinite(trace.x).all() and np.isfinite(trace.s).all()
    assert (trace.x[:, M_CH] > 0).all() and (trace.x[:, P_CH] > 0).all()
    T_ch = [chamber_temperature(x[M_CH], x[P_CH], x[X_PST], params.p) for x in trace.x]
    assert 150.0 < min(T_ch) and max(T_ch) < 500.0
    assert (trace.x[:, P_CH] <= max(d[P_SUP], trace.x[0, P_CH]) * 1.001).all()  # no pressure from nowhere
