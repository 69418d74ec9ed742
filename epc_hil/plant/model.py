"""The hybrid plant model of Szimandl & Németh (2013): every hybrid item as a small compiled piece.

All functions are compiled with ``epc_hil.jit.kernel``; ``rhs`` and ``signals`` write into
caller-owned arrays so a fixed-step loop allocates nothing. Vectors follow ``epc_hil.plant.state``; ``p`` is
``Params.p`` indexed by the constants of ``epc_hil.plant.params``.
"""

import math

import numpy as np

from epc_hil.errors import PlantDomainError
from epc_hil.jit import kernel, key_caches_on
from epc_hil.plant import params as P
from epc_hil.plant import state
from epc_hil.plant.state import (
    I, M_CH, N_STATES, OUTPUT_STATES, P_AMB, P_CH, P_SUP, STATE_NAMES, T_AMB, T_SUP, U_SUP,
    V, V_PST, X, X_PST,
)

N_VALVES = 4  # sl, bl feed the chamber; se, be vent it

# Where each group of SIGNAL_NAMES starts (compile-time constants of ``signals``).
S_U_TERM = state.SIGNAL_NAMES.index("u_term_sl")
S_FLOW = state.SIGNAL_NAMES.index("r_sl")
S_T_CH = state.SIGNAL_NAMES.index("T_ch")
S_DIST = state.SIGNAL_NAMES.index("U_sup")

@kernel
def u_term(md, i, U_sup, r_DS, U_BR, mode):
    """Solenoid terminal voltage U_sup - u_pws (Table 2, eqs. 47-49) under the power-stage mode."""
    if mode == P.PWS_SHORTED:
        md = 1.0
    elif mode == P.PWS_OPEN:
        md = 0.0
    if md > 0.0:
        return U_sup * md - r_DS * i  # HM14,1 switched on
    if i > 0.0:
        return U_sup - U_BR  # HM14,2 avalanche: the MOSFET clamps the induced voltage
    return 0.0  # HM14,3 released


@kernel
def solenoid(x, i, N, g0, R_m, mu0, d_arm):
    """Inductance L, dL/dx and magnetic force F_mg (eqs. 20-22, 38-46) for air gap g0 - x."""
    a = mu0 * math.pi * d_arm * d_arm / 4.0  # mu0 A_arm
    gap = max(g0 - x, 0.0)  # the full-stroke stop keeps x below g0; guard the reluctance anyway
    R_R = R_m + gap / a
    L = N * N / R_R
    dL_dx = N * N / (R_R * R_R * a)  # -(N^2/R_R^2) dR_R/dx with dR_R/dx = -1/(mu0 A_arm)
    F_mg = (N * i) ** 2 / (2.0 * R_R * R_R * a)
    return L, dL_dx, F_mg


@kernel
def stop_force(x, v, x_lim1, x_lim2, c, k_stop):
    """End-stop force along +x (Tables 4, 5): stiff spring with contact damping, never pulling."""
    if x < x_lim1:
        return -max(0.0, c * (x_lim1 - x) - k_stop * v)
    if x >= x_lim2:
        return max(0.0, c * (x - x_lim2) + k_stop * v)
    return 0.0


@kernel
def flow_area(x, x_lim1, d):
    """Valve flow cross section (Table 4): closed, curtain pi d x, then the seat bore."""
    lift = x - x_lim1
    if lift <= 0.0:
        return 0.0
    if lift < d / 4.0:
        return math.pi * d * lift
    return math.pi * d * d / 4.0


@kernel
def flow_function(P_ratio, kappa, P_lin):
    """psi(P) of eq. (28): sonic below P_crit (Table 3), linear above P_lin to psi(1) = 0."""
    P_crit = (2.0 / (kappa + 1.0)) ** (kappa / (kappa - 1.0))
    if P_ratio >= 1.0:
        return 0.0
    if P_ratio > P_lin:
        # Laminar region (ISO 6358): linear in the pressure difference, removes the infinite slope.
        return _psi(P_lin, kappa) * (1.0 - P_ratio) / (1.0 - P_lin)
    return _psi(max(P_ratio, P_crit), kappa)


@kernel
def _psi(P_ratio, kappa):
    return math.sqrt(2.0 * kappa / (kappa - 1.0)
                     * (P_ratio ** (2.0 / kappa) - P_ratio ** ((kappa + 1.0) / kappa)))


@kernel
def orifice_flow(p_in, T_in, p_out, A, alpha, kappa, R_gas, P_lin):
    """Mass flow from the high side ``in`` to ``out`` (eq. 28, Table 3); never negative (A6)."""
    if A <= 0.0 or alpha <= 0.0 or p_out >= p_in:
        return 0.0
    return alpha * A * p_in * flow_function(p_out / p_in, kappa, P_lin) / math.sqrt(R_gas * T_in)


@kernel
def two_way_flow(p_a, T_a, p_b, T_b, A, alpha, p):
    """Mass flow from side a to side b, negative from b to a if reverse flow is on.

    The same orifice law (eq. 28) in either direction, the upstream side's pressure and
    temperature setting it. With ``p[REVERSE_FLOW]`` = 0 only a to b passes (A6).
    """
    kappa, R_gas, P_lin = p[P.KAPPA], p[P.R_GAS], p[P.P_LIN]
    if p_a >= p_b or p[P.REVERSE_FLOW] == 0.0:
        return orifice_flow(p_a, T_a, p_b, A, alpha, kappa, R_gas, P_lin)
    return -orifice_flow(p_b, T_b, p_a, A, alpha, kappa, R_gas, P_lin)


@kernel
def load_force(x_pst, load_x, load_F, scale):
    """Clutch disc-spring centre characteristic (Fig. 3): the table, held flat beyond its ends."""
    # Bisection by hand: numba's np.interp on a scalar costs about 0.5 us, 40 times this.
    n = load_x.size
    if x_pst <= load_x[0]:
        return scale * load_F[0]
    if x_pst >= load_x[n - 1]:
        return scale * load_F[n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if load_x[mid] <= x_pst:
            lo = mid
        else:
            hi = mid
    w = (x_pst - load_x[lo]) / (load_x[hi] - load_x[lo])
    return scale * (load_F[lo] + w * (load_F[hi] - load_F[lo]))


@kernel
def friction_force(v, F_other, F_max, m, v_stick, tau_stick):
    """Piston friction (Table 6) with Karnopp's stick band |v| <= v_stick.

    Inside the band static friction takes whatever force stops the piston within tau_stick,
    up to F_max; so the piston rests while the other forces stay inside the friction band.
    """
    if v > v_stick:
        return F_max
    if v < -v_stick:
        return -F_max
    return min(max(static_friction(v, F_other, m, tau_stick), -F_max), F_max)


@kernel
def static_friction(v, F_other, m, tau_stick):
    """The friction that stops the piston within tau_stick, before the F_max limit."""
    return F_other + m * v / tau_stick


@kernel
def chamber_temperature(m_ch, p_ch, x_pst, p):
    """T_ch = p_ch V / (m_ch R_gas), V = V_d + x_pst A_pst (eqs. 23-27)."""
    return p_ch * (p[P.V_D] + x_pst * p[P.A_PST]) / (m_ch * p[P.R_GAS])


@kernel
def valve_flow(k, x, d, p, T_ch):
    """Mass flow through valve k (eq. 50), positive in its working direction: supply to
    chamber for sl, bl; chamber to ambient for se, be. Negative where it flows back."""
    b = P.VALVE_BASE + k * P.N_VALVE_P
    A = flow_area(x[3 * k + X], p[b + P.X_LIM1], p[b + P.D])
    if k < 2:
        return two_way_flow(d[P_SUP], d[T_SUP], x[P_CH], T_ch, A, p[b + P.ALPHA], p)
    return two_way_flow(x[P_CH], T_ch, d[P_AMB], d[T_AMB], A, p[b + P.ALPHA], p)


@kernel
def leak_flow(x, d, p, T_ch):
    """Leak from the chamber to ambient through the effective area A_LEAK (a fault; 0 by default)."""
    return two_way_flow(x[P_CH], T_ch, d[P_AMB], d[T_AMB], p[P.A_LEAK], 1.0, p)


@kernel
def valve_rhs(k, x, md, U_sup, p, dxdt):
    """Current, velocity and stroke rates of valve k (eqs. 13-15, 20-22, 43)."""
    b = P.VALVE_BASE + k * P.N_VALVE_P
    i, v, xv = x[3 * k + I], x[3 * k + V], x[3 * k + X]
    L, dL_dx, F_mg = solenoid(xv, i, p[b + P.N], p[b + P.G0], p[P.R_M], p[P.MU0], p[b + P.D_ARM])
    u = u_term(md, i, U_sup, p[P.R_DS], p[P.U_BR], p[b + P.PWS_MODE])
    dxdt[3 * k + I] = (u - p[b + P.R] * i - i * dL_dx * v) / L
    c_stop, m = p[P.C_SMV], p[b + P.M]
    if p[b + P.STUCK] != 0.0:
        # Jammed: a clamp as stiff as the stops holds the armature at X_STUCK against all forces.
        force = -c_stop * (xv - p[b + P.X_STUCK]) - p[b + P.K_STOP] * v
    else:
        F_rsp = p[b + P.S] * (xv + p[b + P.X0]) + p[b + P.K] * v
        force = F_mg - F_rsp - stop_force(xv, v, p[b + P.X_LIM1], p[b + P.X_LIM2], c_stop, p[b + P.K_STOP])
    dxdt[3 * k + V] = force / m
    dxdt[3 * k + X] = v


@kernel
def rhs(x, u, d, p, load_x, load_F, dxdt):
    """dx/dt of the whole 16-state model (eqs. 56-77) into ``dxdt``; allocates nothing."""
    for k in range(N_VALVES):
        valve_rhs(k, x, u[k], d[U_SUP], p, dxdt)
    chamber_rhs(x, d, p, dxdt)
    dxdt[V_PST] = piston_acceleration(x[X_PST], x[V_PST], x[P_CH], d[P_AMB], p, load_x, load_F)
    dxdt[X_PST] = x[V_PST]


@kernel
def chamber_rhs(x, d, p, dxdt):
    """Gas mass and pressure rates of the chamber into dxdt[M_CH], dxdt[P_CH].

    Gas entering brings the enthalpy of where it comes from (T_sup through a load valve,
    T_amb through an exhaust valve or the leak flowing back); gas leaving takes T_ch.
    """
    m_ch, p_ch, v_pst, x_pst = x[M_CH], x[P_CH], x[V_PST], x[X_PST]
    T_ch = chamber_temperature(m_ch, p_ch, x_pst, p)
    kappa, A_pst = p[P.KAPPA], p[P.A_PST]
    vol = p[P.V_D] + x_pst * A_pst
    r_load = valve_flow(0, x, d, p, T_ch) + valve_flow(1, x, d, p, T_ch)
    r_vent = valve_flow(2, x, d, p, T_ch) + valve_flow(3, x, d, p, T_ch) + leak_flow(x, d, p, T_ch)
    # Both load valves join the same two sides, so their flows share one sign; so do the vents.
    H_in = d[T_SUP] * max(r_load, 0.0) + d[T_AMB] * max(-r_vent, 0.0)
    H_out = T_ch * (max(-r_load, 0.0) + max(r_vent, 0.0))
    Q = p[P.K_HT] * p[P.A_HT] * (T_ch - d[T_AMB])  # heat loss through the chamber wall
    dxdt[M_CH] = r_load - r_vent  # eq. (2)
    dxdt[P_CH] = (kappa * p[P.R_GAS] / vol * (H_in - H_out)
                  - kappa * p_ch * A_pst * v_pst / vol - (kappa - 1.0) * Q / vol)  # eqs. (30)-(32)


@kernel
def piston_acceleration(x_pst, v_pst, p_ch, p_amb, p, load_x, load_F):
    """m_pst dv/dt = F_p + F_hsp - F_dmp - F_lim - F_load - F_fr (eqs. 11-12, 33-37, Tables 5-6)."""
    F_other, F_max = piston_forces(x_pst, v_pst, p_ch, p_amb, p, load_x, load_F)
    m = p[P.M_PST]
    return (F_other - friction_force(v_pst, F_other, F_max, m, p[P.V_STICK], p[P.TAU_STICK])) / m


@kernel
def piston_forces(x_pst, v_pst, p_ch, p_amb, p, load_x, load_F):
    """(F_other, F_max): every piston force but friction, and the friction's magnitude (Table 6)."""
    gauge_force = (p_ch - p_amb) * p[P.A_PST]
    F_other = (gauge_force
               + p[P.C_HSP] * (p[P.X_HSP0] - x_pst)
               - p[P.K_PST] * v_pst
               - stop_force(x_pst, v_pst, p[P.X_LIM1_PST], p[P.X_LIM2_PST], p[P.C_PST], p[P.K_STOP_PST])
               - load_force(x_pst, load_x, load_F, p[P.LOAD_SCALE]))
    return F_other, p[P.MU_PST] * abs(gauge_force)


@kernel
def signals(x, u, d, p, load_x, load_F, out):
    """The SIGNAL_NAMES vector into ``out``: outputs (eq. 54), u_term, valve flows, T_ch, d."""
    for j in range(len(OUTPUT_STATES)):
        out[j] = x[OUTPUT_STATES[j]]
    for k in range(N_VALVES):
        b = P.VALVE_BASE + k * P.N_VALVE_P
        out[S_U_TERM + k] = u_term(u[k], x[3 * k + I], d[U_SUP], p[P.R_DS], p[P.U_BR], p[b + P.PWS_MODE])
    T_ch = chamber_temperature(x[M_CH], x[P_CH], x[X_PST], p)
    for k in range(N_VALVES):
        out[S_FLOW + k] = valve_flow(k, x, d, p, T_ch)
    out[S_T_CH] = T_ch
    for j in range(len(state.DIST_NAMES)):
        out[S_DIST + j] = d[j]


# Codes of domain_violation beyond the state indices 0..15 (a non-finite state).
DOMAIN_OK, DOMAIN_MASS, DOMAIN_PRESSURE, DOMAIN_TEMPERATURE = -1, N_STATES, N_STATES + 1, N_STATES + 2


@kernel
def domain_violation(x, p):
    """-1 if x is inside the physical domain, else a code for ``check_domain`` to explain."""
    for k in range(N_STATES):
        if not math.isfinite(x[k]):
            return k
    if x[M_CH] <= 0.0:
        return DOMAIN_MASS
    if x[P_CH] <= 0.0:
        return DOMAIN_PRESSURE
    T_ch = chamber_temperature(x[M_CH], x[P_CH], x[X_PST], p)
    if not p[P.T_CH_MIN] <= T_ch <= p[P.T_CH_MAX]:
        return DOMAIN_TEMPERATURE
    return DOMAIN_OK


def check_domain(x: np.ndarray, t: float, p: np.ndarray) -> None:
    """Raise ``PlantDomainError`` naming the state if x left the plant's physical domain."""
    code = domain_violation(x, p)
    if code == DOMAIN_OK:
        return
    if code < N_STATES:
        raise PlantDomainError(STATE_NAMES[code], float(x[code]), t, "not a finite number")
    if code == DOMAIN_MASS:
        raise PlantDomainError("m_ch", float(x[M_CH]), t, "the chamber holds no gas")
    if code == DOMAIN_PRESSURE:
        raise PlantDomainError("p_ch", float(x[P_CH]), t, "chamber pressure must stay positive")
    T_ch = float(chamber_temperature(x[M_CH], x[P_CH], x[X_PST], p))
    raise PlantDomainError("T_ch", T_ch, t, f"outside [{p[P.T_CH_MIN]:g}, {p[P.T_CH_MAX]:g}] K")


key_caches_on(globals(), P, state)
