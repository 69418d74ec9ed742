"""Robustness: random valve commands and disturbance steps inside and beyond IC2."""

import numpy as np
import pytest

from epc_hil.errors import PlantDomainError
from epc_hil.plant.params import load_params
from epc_hil.plant.state import D_DOMAIN_HI, D_DOMAIN_LO, N_STATES, STATE_NAMES
from epc_hil.solver.bench import check_physical, soak


@pytest.mark.parametrize("dt, seconds", [(1e-3, 300.0), (0.5e-3, 60.0), (10e-3, 300.0)])
def test_minutes_of_random_commands_and_disturbances_stay_finite_and_physical(dt, seconds):
    r = soak(seconds, dt=dt)
    assert r["sim_seconds"] == pytest.approx(seconds)
    d_lo, d_hi = np.array(r["disturbance_min"]), np.array(r["disturbance_max"])
    assert np.all(d_lo < D_DOMAIN_LO) and np.all(d_hi > D_DOMAIN_HI)  # beyond IC2 on every side
    lo, hi = r["state_min"], r["state_max"]
    assert all(np.isfinite(v) for v in (*lo.values(), *hi.values()))
    assert lo["p_ch"] >= 0.8e5 * 0.99 and hi["p_ch"] <= 14e5 * 1.01  # between ambient and supply
    assert hi["x_pst"] > 0.015  # the clutch was actually worked
    assert min(lo[n] for n in ("i_sl", "i_bl", "i_se", "i_be")) == 0.0


def test_the_physical_check_names_the_first_state_out_of_range_and_its_time():
    xs = np.zeros((5, N_STATES))
    xs[3, STATE_NAMES.index("i_bl")] = -0.1
    xs[4, STATE_NAMES.index("x_pst")] = 1.0
    with pytest.raises(PlantDomainError) as caught:
        check_physical(xs, load_params().p, np.arange(5) * 1e-3)
    assert caught.value.state == "i_bl" and caught.value.t == pytest.approx(3e-3)
