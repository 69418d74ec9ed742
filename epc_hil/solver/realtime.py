"""The real-time solver: one compiled call advances the plant by exactly one I/O period.

Inputs and disturbances are held over the period (the PWM average model, A14), and the
plant falls into blocks that each get the treatment their stiffness asks for
(``docs/solver.md`` has the measurements behind each choice):

- **valves**: a valve (current, velocity, stroke) depends only on its own duty and the
  supply voltage, and its end stops are stiff (1e7 N/m on a 12 g armature). Each takes the
  linearly implicit trapezoidal rule on substeps of at most ``valve_step``, with a
  forward-difference Jacobian of its three states; a step that would cross a stop edge is
  re-linearised on the far side, where the stop acts. A valve at rest (closed and
  unpowered, or held open at its steady current) is not integrated at all.
- **chamber gas** (m_ch, p_ch): slow; explicit Euler on substeps of at most ``gas_step``,
  with the valve strokes of the substep's middle.
- **piston**: implicit Euler in velocity with Coulomb friction as a set-valued force, so it
  sticks at exactly v = 0 while static friction holds it instead of chattering.

Subnormal floats are flushed to zero after every period: they slow arithmetic several-fold.
"""

import math

import numba
import numpy as np

from epc_hil.plant import model
from epc_hil.plant import params as P
from epc_hil.plant.params import Params
from epc_hil.plant.state import I, M_CH, N_SIGNALS, N_STATES, P_AMB, P_CH, U_SUP, V, V_PST, X, X_PST
from epc_hil.solver.base import Stepper

jit = numba.njit(cache=True)

N_VALVES = 4
VALVE_STEP = 125e-6  # s, default; the valves' trapezoidal rule goes unstable near 250 us
GAS_STEP = 500e-6  # s, default

# Layout of the work vector the kernel takes besides x, u, d and p: one array, because each
# array argument costs about 0.1 us in the call itself.
DT, N_GAS, N_HALF = 0, 1, 2  # period; gas substeps; valve substeps per half gas substep
F = 3  # derivative buffer (N_STATES)
TRIAL = F + N_STATES  # a state where a valve's rates are tried (Jacobian columns, far side)
MID = TRIAL + N_STATES  # the valve strokes of the gas substep's middle, and the gas state
JAC = MID + N_STATES  # the 3x3 iteration matrix I - (h/2) J of one valve, row-major
RATE = JAC + 9  # a valve's rates at the step's start
BASE = RATE + 3  # its rates where the Jacobian is taken
INCR = BASE + 3  # its increment over the step
LOAD = INCR + 3  # the load curve: load_x, then load_F

EDGE_SPLIT = 8  # parts of a valve substep that reaches or leaves a stop
# Forward-difference perturbation of each valve state (A, m/s, m).
FD_STEP = (1e-6, 1e-6, 1e-10)
# A valve none of whose states would move more than this within the period is at rest.
REST = (1e-10, 1e-10, 1e-13)
# An armature on a stop slower than this is held there (m/s); a stop's own transient after
# an impact is over within about 0.1 ms (critically damped), well inside one period.
V_PINNED = 1e-2
TINY = np.finfo(np.float64).tiny  # below it, subnormal


@jit
def _solve3(A, b, out):
    """out = A^-1 b for the row-major 3x3 A (Cramer's rule: cheaper than LU at this size)."""
    a11, a12, a13, a21, a22, a23, a31, a32, a33 = A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7], A[8]
    b1, b2, b3 = b[0], b[1], b[2]
    c1, c2, c3 = a22 * a33 - a23 * a32, a23 * a31 - a21 * a33, a21 * a32 - a22 * a31
    det = a11 * c1 + a12 * c2 + a13 * c3
    out[0] = (b1 * c1 + a12 * (b3 * a23 - b2 * a33) + a13 * (b2 * a32 - b3 * a22)) / det
    out[1] = (a11 * (b2 * a33 - b3 * a23) + b1 * c2 + a13 * (b3 * a21 - b2 * a31)) / det
    out[2] = (a11 * (b3 * a22 - b2 * a32) + a12 * (b2 * a31 - b3 * a21) + b1 * c3) / det


@jit
def _stop_side(x, x_lim1, x_lim2):
    """The piece of the end-stop force (Table 4) at stroke x: -1 seat, 1 full stroke, 0 free."""
    if x < x_lim1:
        return -1
    if x >= x_lim2:
        return 1
    return 0


@jit
def _valve_at_rest(k, x, md, U_sup, p, dt, w):
    o = 3 * k
    model.valve_rhs(k, x, md, U_sup, p, w[F:TRIAL])
    for j in range(3):
        if abs(w[F + o + j]) * dt > REST[j]:
            return False
    return True


@jit
def _iteration_matrix(k, y, md, U_sup, p, h, w):
    """w[JAC] = I - (h/2) J of valve k at state y, whose rates are in w[BASE]."""
    o = 3 * k
    f, trial = w[F:TRIAL], w[TRIAL:MID]  # y may be trial itself
    for j in range(3):
        trial[o + j] = y[o + j]
    for c in range(3):
        y_c = trial[o + c]
        trial[o + c] = y_c + FD_STEP[c]
        model.valve_rhs(k, trial, md, U_sup, p, f)
        for r in range(3):
            w[JAC + 3 * r + c] = -0.5 * h * (f[o + r] - w[BASE + r]) / FD_STEP[c]
        w[JAC + 4 * c] += 1.0
        trial[o + c] = y_c


@jit
def _valve_rates(k, y, md, U_sup, p, w, at):
    o = 3 * k
    model.valve_rhs(k, y, md, U_sup, p, w[F:TRIAL])
    for j in range(3):
        w[at + j] = w[F + o + j]


@jit
def _trapezoid_increment(k, x, md, U_sup, p, h, w):
    """w[INCR] = h (I - (h/2) J)^-1 f(x) for valve k; True if the step crosses a stop edge.

    A crossing step is linearised where it ends, or the stop's stiffness would enter
    explicitly and throw the armature back.
    """
    o = 3 * k
    b = P.VALVE_BASE + k * P.N_VALVE_P
    x_lim1, x_lim2 = p[b + P.X_LIM1], p[b + P.X_LIM2]
    trial = w[TRIAL:MID]
    rate, incr, jac = w[RATE:BASE], w[INCR:LOAD], w[JAC:RATE]
    _valve_rates(k, x, md, U_sup, p, w, RATE)
    w[BASE:INCR] = rate
    _iteration_matrix(k, x, md, U_sup, p, h, w)
    _solve3(jac, rate, incr)
    side = _stop_side(x[o + X], x_lim1, x_lim2)
    crossed = _stop_side(x[o + X] + h * incr[X], x_lim1, x_lim2) != side
    if crossed:
        for j in range(3):
            trial[o + j] = x[o + j] + h * incr[j]
        _valve_rates(k, trial, md, U_sup, p, w, BASE)
        _iteration_matrix(k, trial, md, U_sup, p, h, w)
        _solve3(jac, rate, incr)
    for j in range(3):
        incr[j] *= h
    return crossed


@jit
def _valve_apply(k, x, w):
    o = 3 * k
    for j in range(3):
        x[o + j] += w[INCR + j]
    if x[o + I] < 0.0:
        x[o + I] = 0.0  # the avalanche clamp stops at zero current (Table 2, released)


@jit
def _valve_substeps(k, x, md, U_sup, p, h, n, w):
    """n linearly implicit trapezoidal steps of valve k; one that reaches or leaves a stop is
    taken again in EDGE_SPLIT parts, so the impact is resolved rather than overshot."""
    for _ in range(n):
        if _trapezoid_increment(k, x, md, U_sup, p, h, w):
            for _ in range(EDGE_SPLIT):
                _trapezoid_increment(k, x, md, U_sup, p, h / EDGE_SPLIT, w)
                _valve_apply(k, x, w)
        else:
            _valve_apply(k, x, w)


@jit
def _valve_pinned_step(k, x, md, U_sup, p, dt, w):
    """Advance valve k over the whole period if its armature is held on a stop.

    The current then follows the solenoid's RL circuit with the inductance of that stroke:
    exponential Euler, exact for it. The armature takes backward Euler with the force of
    the new current, which leaves it where the stiff stop balances that force. Returns
    False, with x untouched, if the armature is not held on a stop for the whole period.
    """
    o = 3 * k
    b = P.VALVE_BASE + k * P.N_VALVE_P
    x_lim1, x_lim2 = p[b + P.X_LIM1], p[b + P.X_LIM2]
    side = _stop_side(x[o + X], x_lim1, x_lim2)
    if side == 0 or abs(x[o + V]) > V_PINNED:
        return False
    f, trial = w[F:TRIAL], w[TRIAL:MID]
    for j in range(3):
        trial[o + j] = x[o + j]
    model.valve_rhs(k, trial, md, U_sup, p, f)
    di_dt = f[o + I]
    trial[o + I] += FD_STEP[I]
    model.valve_rhs(k, trial, md, U_sup, p, f)
    rate = (f[o + I] - di_dt) / FD_STEP[I]  # -(R + r_DS) / L, or 0 once released
    z = rate * dt
    i_new = x[o + I] + di_dt * dt * (math.expm1(z) / z if abs(z) > 1e-12 else 1.0)
    trial[o + I] = max(i_new, 0.0)
    model.valve_rhs(k, trial, md, U_sup, p, f)
    a, v = f[o + V], x[o + V]
    trial[o + X] += FD_STEP[X]
    model.valve_rhs(k, trial, md, U_sup, p, f)
    da_dx = (f[o + V] - a) / FD_STEP[X]
    trial[o + X] = x[o + X]
    trial[o + V] += FD_STEP[V]
    model.valve_rhs(k, trial, md, U_sup, p, f)
    da_dv = (f[o + V] - a) / FD_STEP[V]
    v_new = v + dt * (a + dt * da_dx * v) / (1.0 - dt * da_dv - dt * dt * da_dx)
    x_new = x[o + X] + dt * v_new
    if _stop_side(x_new, x_lim1, x_lim2) != side:
        return False
    # Held means balanced: an armature leaving the stop (whose force then drops out of the
    # linearisation) ends far from balance.
    trial[o + V], trial[o + X] = v_new, x_new
    model.valve_rhs(k, trial, md, U_sup, p, f)
    if abs(f[o + V]) * dt > V_PINNED:
        return False
    x[o + I], x[o + V], x[o + X] = trial[o + I], v_new, x_new
    return True


@jit
def _gas_substep(x, mid, d, p, H, w):
    """Explicit Euler of m_ch and p_ch; ``mid`` holds the valve strokes of the substep's middle."""
    for j in range(M_CH, N_STATES):
        mid[j] = x[j]
    f = w[F:TRIAL]
    model.chamber_rhs(mid, d, p, f)
    x[M_CH] += H * f[M_CH]
    x[P_CH] += H * f[P_CH]


@jit
def _piston_substep(x, d, p, load_x, load_F, H):
    """Implicit Euler of the piston, friction set-valued (Table 6): v = 0 while it holds.

    The other forces are linearised in position and velocity (stops, damping, holder
    spring, load curve); friction then either stops the piston within the step or slides
    it on by its full value.
    """
    x_pst, v_pst, p_ch, p_amb = x[X_PST], x[V_PST], x[P_CH], d[P_AMB]
    F_other, F_max = model.piston_forces(x_pst, v_pst, p_ch, p_amb, p, load_x, load_F)
    dx, dv = 1e-9, 1e-6
    dF_dx = (model.piston_forces(x_pst + dx, v_pst, p_ch, p_amb, p, load_x, load_F)[0] - F_other) / dx
    dF_dv = (model.piston_forces(x_pst, v_pst + dv, p_ch, p_amb, p, load_x, load_F)[0] - F_other) / dv
    m_eff = p[P.M_PST] - H * dF_dv - H * H * dF_dx
    v_free = v_pst + H * (F_other + H * dF_dx * v_pst) / m_eff
    slip = H * F_max / m_eff  # the velocity friction can take away within the step
    if abs(v_free) <= slip:
        v_new = 0.0
    else:
        v_new = v_free - math.copysign(slip, v_free)
    x[V_PST] = v_new
    x[X_PST] = x_pst + H * v_new


@jit
def _advance(x, u, d, p, w):
    """Advance x by the period w[DT]; returns ``model.domain_violation`` of the new state."""
    dt, n_gas, n_half = w[DT], int(w[N_GAS]), int(w[N_HALF])
    H = dt / n_gas
    h = H / (2 * n_half)
    n_load = (w.size - LOAD) // 2
    load_x, load_F = w[LOAD:LOAD + n_load], w[LOAD + n_load:]
    mid = w[MID:JAC]
    moving = 0
    for k in range(N_VALVES):
        if not (_valve_at_rest(k, x, u[k], d[U_SUP], p, dt, w)
                or _valve_pinned_step(k, x, u[k], d[U_SUP], p, dt, w)):
            moving |= 1 << k
    for _ in range(n_gas):
        for k in range(N_VALVES):
            if moving & (1 << k):
                _valve_substeps(k, x, u[k], d[U_SUP], p, h, n_half, w)
        for j in range(M_CH):
            mid[j] = x[j]
        for k in range(N_VALVES):
            if moving & (1 << k):
                _valve_substeps(k, x, u[k], d[U_SUP], p, h, n_half, w)
        _gas_substep(x, mid, d, p, H, w)
        _piston_substep(x, d, p, load_x, load_F, H)
    for j in range(N_STATES):
        if abs(x[j]) < TINY:
            x[j] = 0.0
    return model.domain_violation(x, p)


class RealTimeStepper(Stepper):
    """Fixed-step compiled solver: each ``advance`` is one call of a fixed, bounded amount of work.

    ``valve_step`` and ``gas_step`` bound the valve and chamber substeps; a period is cut
    into equal substeps no longer than these. Pass ``u`` and ``d`` as float64 arrays.
    """

    def __init__(self, params: Params, x0: np.ndarray, t0: float = 0.0,
                 valve_step: float = VALVE_STEP, gas_step: float = GAS_STEP):
        if not (valve_step > 0.0 and gas_step > 0.0):
            raise ValueError(f"valve_step and gas_step must be positive, got {valve_step}, {gas_step}")
        self.params = params
        self.p = params.p.copy()
        self.valve_step, self.gas_step = float(valve_step), float(gas_step)
        n_load = len(params.load_x)
        self._work = np.zeros(LOAD + 2 * n_load)
        self._work[LOAD:LOAD + n_load] = params.load_x
        self._work[LOAD + n_load:] = params.load_F
        self._dt = 0.0
        self.reset(x0, t0)

    def reset(self, x0: np.ndarray, t0: float = 0.0) -> None:
        x = np.array(x0, dtype=float)
        if x.shape != (N_STATES,):
            raise ValueError(f"x0 must have {N_STATES} states, got shape {x.shape}")
        self.x, self.t = x, float(t0)
        model.check_domain(self.x, self.t, self.p)

    def substeps(self, dt: float) -> tuple[int, int]:
        """(gas substeps, valve substeps) of a period dt."""
        n_gas = math.ceil(dt / self.gas_step - 1e-9)
        n_half = math.ceil(dt / n_gas / (2.0 * self.valve_step) - 1e-9)
        return n_gas, 2 * n_half * n_gas

    def advance(self, u: np.ndarray, d: np.ndarray, dt: float) -> None:
        if dt != self._dt:
            self._set_period(dt)
        code = _advance(self.x, u, d, self.p, self._work)
        self.t += dt
        if code != model.DOMAIN_OK:
            model.check_domain(self.x, self.t, self.p)

    def signals(self, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        out = np.empty(N_SIGNALS)
        model.signals(self.x, np.asarray(u, float), np.asarray(d, float), self.p,
                      self.params.load_x, self.params.load_F, out)
        return out

    def _set_period(self, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"the period must be a positive time, got {dt!r}")
        n_gas, n_valve = self.substeps(dt)
        self._work[DT], self._work[N_GAS], self._work[N_HALF] = dt, n_gas, n_valve // (2 * n_gas)
        self._dt = dt
