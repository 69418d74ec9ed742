"""Each hybrid item of Tables 2-6 on its own, against the paper's formulas."""

import math

import numpy as np
import pytest

from epc_hil.errors import PlantDomainError
from epc_hil.plant import model
from epc_hil.plant import params as P
from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.params import load_params
from epc_hil.plant.state import D_NOMINAL, M_CH, N_SIGNALS, N_STATES, P_CH, SIGNAL_NAMES, V_PST, X_PST

KAPPA, R_GAS, P_LIN = 1.4, 287.14, 0.999
P_CRIT = (2 / 2.4) ** 3.5


@pytest.fixture(scope="module")
def params():
    return load_params()


def test_switched_on_terminal_voltage_is_duty_times_supply_less_switch_drop():
    assert model.u_term(0.5, 2.0, 24.0, 0.071, 71.0, P.PWS_NORMAL) == pytest.approx(12.0 - 0.142)


def test_switched_off_current_meets_the_avalanche_clamp():
    assert model.u_term(0.0, 0.3, 24.0, 0.071, 71.0, P.PWS_NORMAL) == pytest.approx(24.0 - 71.0)


def test_released_stage_gives_no_voltage():
    assert model.u_term(0.0, 0.0, 24.0, 0.071, 71.0, P.PWS_NORMAL) == 0.0


def test_shorted_stage_drives_fully_whatever_the_duty():
    assert model.u_term(0.0, 1.0, 24.0, 0.071, 71.0, P.PWS_SHORTED) == pytest.approx(24.0 - 0.071)


def test_open_stage_ignores_the_duty_and_clamps_the_current():
    assert model.u_term(1.0, 1.0, 24.0, 0.071, 71.0, P.PWS_OPEN) == pytest.approx(-47.0)


def test_flow_area_is_closed_then_curtain_then_seat_bore_and_continuous():
    d = 0.0015
    assert model.flow_area(-1e-6, 0.0, d) == 0.0
    assert model.flow_area(1e-4, 0.0, d) == pytest.approx(math.pi * d * 1e-4)
    assert model.flow_area(1e-3, 0.0, d) == pytest.approx(math.pi * d * d / 4)
    below, above = model.flow_area(d / 4 - 1e-12, 0.0, d), model.flow_area(d / 4, 0.0, d)
    assert below == pytest.approx(above, rel=1e-8)


def test_sonic_flow_does_not_depend_on_the_downstream_pressure():
    flows = [model.orifice_flow(9.5e5, 293.0, p_out, 1e-6, 0.6, KAPPA, R_GAS, P_LIN)
             for p_out in (1e5, 3e5, 0.99 * P_CRIT * 9.5e5)]
    assert flows[0] == pytest.approx(flows[1], rel=1e-14) == pytest.approx(flows[2], rel=1e-14)
    psi_crit = math.sqrt(2 * KAPPA / (KAPPA - 1) * (P_CRIT ** (2 / KAPPA) - P_CRIT ** (2.4 / KAPPA)))
    assert flows[0] == pytest.approx(0.6e-6 * 9.5e5 * psi_crit / math.sqrt(R_GAS * 293.0), rel=1e-12)


def test_subsonic_flow_falls_to_zero_and_never_reverses():
    flows = [model.orifice_flow(5e5, 293.0, p_out, 1e-6, 0.6, KAPPA, R_GAS, P_LIN)
             for p_out in (3e5, 4e5, 4.9e5, 5e5, 6e5)]
    assert flows[0] > flows[1] > flows[2] > 0.0
    assert flows[3] == 0.0 and flows[4] == 0.0


def test_linear_region_joins_eq_28_continuously_and_is_linear():
    psi = [model.flow_function(P_ratio, KAPPA, P_LIN) for P_ratio in (P_LIN - 1e-12, P_LIN, 0.9995)]
    assert psi[0] == pytest.approx(psi[1], rel=1e-6)
    assert psi[2] == pytest.approx(psi[1] / 2, rel=1e-12)


def test_end_stop_pushes_back_and_never_pulls():
    c, k = 1e7, 700.0
    assert model.stop_force(-1e-6, 0.0, 0.0, 1e-3, c, k) == pytest.approx(-10.0)
    assert model.stop_force(1e-3 + 1e-6, 0.0, 0.0, 1e-3, c, k) == pytest.approx(10.0)
    assert model.stop_force(5e-4, 1.0, 0.0, 1e-3, c, k) == 0.0
    assert model.stop_force(1e-3 + 1e-6, -1.0, 0.0, 1e-3, c, k) == 0.0  # separating fast


def test_magnetic_force_is_the_coenergy_derivative_of_the_inductance():
    # F_mg = i^2/2 dL/dx holds for a linear magnetic circuit: a wrong dL/dx or F_mg breaks it.
    N, g0, R_m, mu0, d_arm = 600.0, 1.1e-3, 1.2e7, 4e-7 * math.pi, 0.010
    L, dL_dx, F_mg = model.solenoid(4e-4, 2.0, N, g0, R_m, mu0, d_arm)
    h = 1e-9
    numeric = (model.solenoid(4e-4 + h, 2.0, N, g0, R_m, mu0, d_arm)[0]
               - model.solenoid(4e-4 - h, 2.0, N, g0, R_m, mu0, d_arm)[0]) / (2 * h)
    assert dL_dx == pytest.approx(numeric, rel=1e-6)
    assert F_mg == pytest.approx(0.5 * 2.0**2 * dL_dx, rel=1e-12)
    assert model.solenoid(8e-4, 2.0, N, g0, R_m, mu0, d_arm)[2] > F_mg  # the gap closes as it opens


def test_friction_holds_inside_the_band_and_slides_outside():
    assert model.friction_force(0.0, 500.0, 900.0, 9.4, 1e-4, 1e-3) == 500.0  # sticks
    assert model.friction_force(0.0, 1500.0, 900.0, 9.4, 1e-4, 1e-3) == 900.0  # breaks away
    assert model.friction_force(0.01, -5000.0, 900.0, 9.4, 1e-4, 1e-3) == 900.0  # opposes motion
    assert model.friction_force(-0.01, 0.0, 900.0, 9.4, 1e-4, 1e-3) == -900.0


def test_state_82_lies_inside_the_friction_band(params):
    x = INITIAL_STATES["disengaged"]
    gauge = (x[P_CH] - 1e5) * 0.0227
    holder = 1e4 * (0.06 - x[X_PST])
    load = model.load_force(x[X_PST], params.load_x, params.load_F, 1.0)
    assert abs(gauge + holder - load) < 0.5 * 0.1391 * gauge


def test_engaged_load_holds_the_piston_against_the_holder_spring(params):
    assert model.load_force(0.0, params.load_x, params.load_F, 1.0) > 1e4 * 0.06 + 500.0


def test_rhs_at_state_82_holds_piston_and_gas_and_seats_the_armatures(params):
    dxdt = np.full(N_STATES, np.nan)
    x = INITIAL_STATES["disengaged"].copy()
    model.rhs(x, np.zeros(4), D_NOMINAL, params.p, params.load_x, params.load_F, dxdt)
    assert dxdt[M_CH] == 0.0 and dxdt[V_PST] == 0.0 and dxdt[X_PST] == 0.0
    assert np.all(dxdt[0:12:3] == 0.0)  # no current flows
    assert np.all(dxdt[1:12:3] < 0.0)  # the return springs press the armatures onto their seats
    assert dxdt[P_CH] > 0.0  # the chamber at 288.6 K gains heat from the 293 K ambient


def test_signals_carry_outputs_voltages_flows_temperature_and_disturbances(params):
    out = np.full(N_SIGNALS, np.nan)
    x = INITIAL_STATES["engaged"].copy()
    model.signals(x, np.array([1.0, 0, 0, 0]), D_NOMINAL, params.p, params.load_x, params.load_F, out)
    sig = dict(zip(SIGNAL_NAMES, out))
    assert sig["u_term_sl"] == 24.0 and sig["u_term_bl"] == 0.0
    assert sig["r_sl"] == 0.0  # still closed
    assert sig["T_ch"] == pytest.approx(1e5 * 5.5982e-4 / (6.82e-4 * 287.14))
    assert sig["p_sup"] == 9.5e5 and sig["p_ch"] == 1e5


@pytest.mark.parametrize("index, value, state", [
    (P_CH, np.nan, "p_ch"), (M_CH, -1e-6, "m_ch"), (P_CH, -5.0, "p_ch"), (P_CH, 1e3, "T_ch"),
])
def test_domain_check_names_the_state_that_left(params, index, value, state):
    x = INITIAL_STATES["engaged"].copy()
    x[index] = value
    with pytest.raises(PlantDomainError, match=state) as err:
        model.check_domain(x, 0.25, params.p)
    assert err.value.state == state and err.value.t == 0.25
