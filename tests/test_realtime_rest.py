"""No chatter at rest: stuck friction, seated and held valves stay still, period after period."""

import numpy as np

from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.params import load_params
from epc_hil.plant.state import D_NOMINAL, V_PST, X_PST
from epc_hil.solver.realtime import RealTimeStepper

PARAMS = load_params()


def states(x0, u, seconds, dt=1e-3):
    s = RealTimeStepper(PARAMS, x0)
    u, d = np.asarray(u, float), D_NOMINAL.copy()
    rows = []
    for _ in range(int(round(seconds / dt))):
        s.advance(u, d, dt)
        rows.append(s.x.copy())
    return np.array(rows)


def test_engagement_start_state_82_stays_stuck_with_the_piston_exactly_still():
    xs = states(INITIAL_STATES["disengaged"], np.zeros(4), 2.0)
    assert np.all(xs[:, V_PST] == 0.0)
    assert np.ptp(xs[:, X_PST]) == 0.0
    # Closed, unpowered valves: once the armatures have sunk onto their seat springs (the
    # state gives them zero stroke), not a bit moves.
    assert np.all(xs[20:, :12] == xs[20, :12])


def test_engaged_piston_rests_on_its_stop_without_chatter():
    xs = states(INITIAL_STATES["engaged"], np.zeros(4), 1.0)
    v, x = xs[100:, V_PST], xs[100:, X_PST]
    assert np.count_nonzero(np.diff(np.sign(v))) == 0
    # The only motion: the gas warming to ambient lifts the piston on its stop spring by nm.
    assert np.all(np.diff(x) >= 0.0) and np.ptp(x) < 1e-8


def test_held_open_valves_sit_still_on_their_full_stroke_stops():
    xs = states(INITIAL_STATES["engaged"], [1.0, 1.0, 0.0, 0.0], 0.4)
    for k in (0, 1):
        v, stroke = xs[100:, 3 * k + 1], xs[100:, 3 * k + 2]
        assert np.abs(v).max() < 1e-6
        assert np.ptp(stroke) < 1e-9
