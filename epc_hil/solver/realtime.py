"""The real-time solver: one compiled call advances the plant by exactly one I/O period.

Inputs and disturbances are held over the period (the PWM average model, A14), and the
plant falls into blocks that each get the treatment their stiffness asks for
(``docs/solver.md`` has the measurements behind each choice):

- **valves**: a valve (current, velocity, stroke) depends only on its own duty and the
  supply voltage, and its end stops are stiff (1e7 N/m on a 12 g armature). Each period a
  valve is in one of three modes. At rest (closed and unpowered, or open at its steady
  current): not integrated at all. Held on a stop: one step over the period, the current
  by exponential Euler (its RL circuit is linear while the armature stands), the armature
  by backward Euler onto the stop's balance. Moving: the linearly implicit trapezoidal
  rule on substeps of at most ``valve_step``, with a forward-difference Jacobian of its
  three states, re-linearised on the far side of a stop edge it crosses.
- **chamber gas** (m_ch, p_ch): slow; explicit Euler on substeps of at most ``gas_step``,
  with the valve strokes of the substep's middle and the piston carried there by its last
  acceleration.
- **piston**: implicit Euler in velocity with Coulomb friction as a set-valued force, so it
  sticks at exactly v = 0 while static friction holds it instead of chattering.

Subnormal floats are flushed to zero after every period: they slow arithmetic several-fold.
"""

import math

import numba
import numpy as np

from epc_hil.errors import ConfigError
from epc_hil.jit import kernel, key_caches_on
from epc_hil.plant import model
from epc_hil.plant import params as P
from epc_hil.plant import state
from epc_hil.plant.params import Params
from epc_hil.plant.profile import check_inputs
from epc_hil.plant.state import I, M_CH, N_STATES, P_AMB, P_CH, U_SUP, V, V_PST, X, X_PST
from epc_hil.solver.base import Stepper


N_VALVES = 4
VALVE_STEP = 125e-6  # s, default; the valves' trapezoidal rule goes unstable near 250 us
GAS_STEP = 500e-6  # s, default

# Layout of the work vector, the kernel's one array besides u and d: each array argument
# costs about 0.1 us in the call itself, a twentieth of a quiet period's work.
DT, N_GAS, N_HALF, ACC = 0, 1, 2, 3  # period; gas substeps; valve substeps per half gas substep; piston acceleration
XS = 4  # the state x (the stepper's x is a view of it)
PS = XS + N_STATES  # the live parameters p (the stepper's p is a view of it)
F = PS + P.N_P  # derivative buffer (N_STATES)
TRIAL = F + N_STATES  # a state where a valve's rates are tried (Jacobian columns, far side)
MID = TRIAL + N_STATES  # the valve strokes of the gas substep's middle, and the gas state
LIN = MID + N_STATES  # the valves' linear algebra, laid out as below
SEEN = LIN + 18 + 9 * N_VALVES  # the period, U_sup, the duties and p of the last period, as below
MEMO = SEEN + 2 + N_VALVES + P.N_P  # what each valve's mode learnt, laid out as below
LOAD = MEMO + 5 * N_VALVES  # the load curve: load_x, then load_F
# Within LIN: an iteration matrix I - (h/2) J (row-major), the rates at the step's start,
# the rates where J is taken, the increment, then each valve's J (row-major), kept over a
# gas substep: the Jacobian changes slowly but at the stop edges, where it is taken anew.
W, RATE, BASE, INCR, JAC = 0, 9, 12, 15, 18
# Within MEMO, per valve (5 entries each), valid while its duty, U_sup, p and the period
# stay as they were: at rest (1) or not (0); the stop it is held on (0: none known); there
# d(di/dt)/di of the current, and da/dx, da/dv of the armature's acceleration.
RESTING, HELD_SIDE, HELD_RATE, HELD_DA_DX, HELD_DA_DV = range(5)
# Within SEEN: the period, U_sup, the four duties, then p.
SEEN_DT, SEEN_U_SUP, SEEN_U, SEEN_P = 0, 1, 2, 2 + N_VALVES

EDGE_SPLIT = 8  # parts of a valve substep that reaches or leaves a stop
# Forward-difference perturbation of each valve state (A, m/s, m).
FD_STEP = (1e-6, 1e-6, 1e-10)
# A valve none of whose states would move more than this within the period is at rest.
REST = (1e-10, 1e-10, 1e-13)
# An armature on a stop slower than this is held there (m/s); a stop's own transient after
# an impact is over within about 0.1 ms (critically damped), well inside one period.
V_PINNED = 1e-2
TINY = np.finfo(np.float64).tiny  # below it, subnormal
# Signal vectors are rows of a block allocated at once: each is a vector of its own, as a
# fresh np.empty, at about half its cost (making a numpy array costs as much as a kernel call).
SIGNAL_ROWS = 256
BAD_INPUT = -2  # the kernel's answer to inputs outside their sense (model codes are >= -1)
_NDARRAY = np.ndarray
_FLOAT64 = np.dtype(np.float64)


@kernel
def _solve3(lin):
    """lin[INCR] = lin[W]^-1 lin[RATE] (Cramer's rule: cheaper than LU at this size)."""
    a11, a12, a13 = lin[W], lin[W + 1], lin[W + 2]
    a21, a22, a23 = lin[W + 3], lin[W + 4], lin[W + 5]
    a31, a32, a33 = lin[W + 6], lin[W + 7], lin[W + 8]
    b1, b2, b3 = lin[RATE], lin[RATE + 1], lin[RATE + 2]
    c1, c2, c3 = a22 * a33 - a23 * a32, a23 * a31 - a21 * a33, a21 * a32 - a22 * a31
    det = a11 * c1 + a12 * c2 + a13 * c3
    lin[INCR] = (b1 * c1 + a12 * (b3 * a23 - b2 * a33) + a13 * (b2 * a32 - b3 * a22)) / det
    lin[INCR + 1] = (a11 * (b2 * a33 - b3 * a23) + b1 * c2 + a13 * (b3 * a21 - b2 * a31)) / det
    lin[INCR + 2] = (a11 * (b3 * a22 - b2 * a32) + a12 * (b2 * a31 - b3 * a21) + b1 * c3) / det


@kernel
def _stop_side(x, x_lim1, x_lim2):
    """The piece of the end-stop force (Table 4) at stroke x: -1 seat, 1 full stroke, 0 free."""
    if x < x_lim1:
        return -1
    if x >= x_lim2:
        return 1
    return 0


@kernel
def _valve_at_rest(k, x, md, U_sup, p, dt, f):
    o = 3 * k
    model.valve_rhs(k, x, md, U_sup, p, f)
    for j in range(3):
        if abs(f[o + j]) * dt > REST[j]:
            return False
    return True


@kernel
def _jacobian(k, y, md, U_sup, p, f, trial, lin):
    """J of valve k at state y, whose rates are in lin[BASE], by forward differences."""
    o, J = 3 * k, JAC + 9 * k
    for j in range(3):
        trial[o + j] = y[o + j]  # y may be trial itself
    for c in range(3):
        y_c = trial[o + c]
        trial[o + c] = y_c + FD_STEP[c]
        model.valve_rhs(k, trial, md, U_sup, p, f)
        for r in range(3):
            lin[J + 3 * r + c] = (f[o + r] - lin[BASE + r]) / FD_STEP[c]
        trial[o + c] = y_c


@kernel
def _solve_trapezoid(k, h, lin):
    """lin[INCR] = h (I - (h/2) J)^-1 lin[RATE] with valve k's J."""
    J = JAC + 9 * k
    for e in range(9):
        lin[W + e] = -0.5 * h * lin[J + e]
    for c in range(3):
        lin[W + 4 * c] += 1.0
    _solve3(lin)
    for j in range(3):
        lin[INCR + j] *= h


@kernel
def _valve_rates(k, y, md, U_sup, p, f, lin, at):
    o = 3 * k
    model.valve_rhs(k, y, md, U_sup, p, f)
    for j in range(3):
        lin[at + j] = f[o + j]


@kernel
def _trapezoid_increment(k, x, md, U_sup, p, h, fresh, f, trial, lin):
    """lin[INCR] = h (I - (h/2) J)^-1 f(x) for valve k, J taken at x if ``fresh``; True if
    the step crosses a stop edge.

    A crossing step is linearised where it ends, or the stop's stiffness would enter
    explicitly and throw the armature back.
    """
    o = 3 * k
    b = P.VALVE_BASE + k * P.N_VALVE_P
    x_lim1, x_lim2 = p[b + P.X_LIM1], p[b + P.X_LIM2]
    _valve_rates(k, x, md, U_sup, p, f, lin, RATE)
    if fresh:
        for j in range(3):
            lin[BASE + j] = lin[RATE + j]
        _jacobian(k, x, md, U_sup, p, f, trial, lin)
    _solve_trapezoid(k, h, lin)
    side = _stop_side(x[o + X], x_lim1, x_lim2)
    crossed = _stop_side(x[o + X] + lin[INCR + X], x_lim1, x_lim2) != side
    if crossed:
        for j in range(3):
            trial[o + j] = x[o + j] + lin[INCR + j]
        _valve_rates(k, trial, md, U_sup, p, f, lin, BASE)
        _jacobian(k, trial, md, U_sup, p, f, trial, lin)
        _solve_trapezoid(k, h, lin)
    return crossed


@kernel
def _valve_apply(k, x, lin):
    o = 3 * k
    for j in range(3):
        x[o + j] += lin[INCR + j]
    if x[o + I] < 0.0:
        x[o + I] = 0.0  # the avalanche clamp stops at zero current (Table 2, released)


@kernel
def _valve_substeps(k, x, md, U_sup, p, h, n, fresh, f, trial, lin):
    """n linearly implicit trapezoidal steps of valve k; one that reaches or leaves a stop is
    taken again in EDGE_SPLIT parts, so the impact is resolved rather than overshot."""
    for _ in range(n):
        if _trapezoid_increment(k, x, md, U_sup, p, h, fresh, f, trial, lin):
            for _ in range(EDGE_SPLIT):
                _trapezoid_increment(k, x, md, U_sup, p, h / EDGE_SPLIT, False, f, trial, lin)
                _valve_apply(k, x, lin)
        else:
            _valve_apply(k, x, lin)
        fresh = False


@kernel
def _valve_pinned_step(k, x, md, U_sup, p, dt, f, trial, memo):
    """Advance valve k over the whole period if its armature is held on a stop.

    The current then follows the solenoid's RL circuit with the inductance of that stroke:
    exponential Euler, exact for it. The armature takes backward Euler with the force of
    the new current, which leaves it where the stiff stop balances that force. Returns
    False, with x untouched, if the armature is not held on a stop for the whole period.
    ``f`` holds the valve's rates at x on entry (``_valve_at_rest`` left them there). The
    derivatives are taken once per hold and kept in ``memo`` while the inputs stay.
    """
    o, m = 3 * k, 5 * k
    b = P.VALVE_BASE + k * P.N_VALVE_P
    x_lim1, x_lim2 = p[b + P.X_LIM1], p[b + P.X_LIM2]
    side = _stop_side(x[o + X], x_lim1, x_lim2)
    if side == 0 or abs(x[o + V]) > V_PINNED:
        return False
    known = memo[m + HELD_SIDE] == side
    di_dt = f[o + I]
    for j in range(3):
        trial[o + j] = x[o + j]
    if not known:
        trial[o + I] += FD_STEP[I]
        model.valve_rhs(k, trial, md, U_sup, p, f)
        memo[m + HELD_RATE] = (f[o + I] - di_dt) / FD_STEP[I]  # -(R + r_DS) / L, or 0 once released
    z = memo[m + HELD_RATE] * dt
    i_new = x[o + I] + di_dt * dt * (math.expm1(z) / z if abs(z) > 1e-12 else 1.0)
    trial[o + I] = max(i_new, 0.0)
    model.valve_rhs(k, trial, md, U_sup, p, f)
    a, v = f[o + V], x[o + V]
    if not known:
        trial[o + X] += FD_STEP[X]
        model.valve_rhs(k, trial, md, U_sup, p, f)
        memo[m + HELD_DA_DX] = (f[o + V] - a) / FD_STEP[X]
        trial[o + X] = x[o + X]
        trial[o + V] += FD_STEP[V]
        model.valve_rhs(k, trial, md, U_sup, p, f)
        memo[m + HELD_DA_DV] = (f[o + V] - a) / FD_STEP[V]
        memo[m + HELD_SIDE] = side
    da_dx, da_dv = memo[m + HELD_DA_DX], memo[m + HELD_DA_DV]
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


@kernel
def _forget_what_changed(u, d, p, dt, seen, memo):
    """Clear the memo of every valve whose inputs changed since the last period."""
    n_p = p.size
    same = seen[SEEN_DT] == dt and seen[SEEN_U_SUP] == d[U_SUP]
    for j in range(n_p):
        same = same and seen[SEEN_P + j] == p[j]
    if not same:
        seen[SEEN_DT], seen[SEEN_U_SUP] = dt, d[U_SUP]
        for j in range(n_p):
            seen[SEEN_P + j] = p[j]
    for k in range(N_VALVES):
        if not same or seen[SEEN_U + k] != u[k]:
            seen[SEEN_U + k] = u[k]
            memo[5 * k + RESTING] = 0.0
            memo[5 * k + HELD_SIDE] = 0.0


@kernel
def _gas_substep(x, mid, d, p, H, f, acc):
    """Explicit Euler of m_ch and p_ch at the substep's middle: ``mid`` holds the valve strokes
    there, and the piston is carried there with ``acc``, its acceleration over the last substep.

    The chamber's volume work follows the piston closely (a snap-back of the clutch compresses
    the gas within milliseconds): taken at the substep's start it lags by half a substep, the
    first-order error that set the piston travel error. A stuck piston stays where it is.
    """
    for j in range(M_CH, N_STATES):
        mid[j] = x[j]
    if x[V_PST] != 0.0:
        mid[V_PST] = x[V_PST] + 0.5 * H * acc
        mid[X_PST] = x[X_PST] + 0.5 * H * (x[V_PST] + 0.25 * H * acc)
    model.chamber_rhs(mid, d, p, f)
    x[M_CH] += H * f[M_CH]
    x[P_CH] += H * f[P_CH]


@kernel
def _piston_substep(x, d, p, load_x, load_F, H):
    """Implicit Euler of the piston, friction set-valued (Table 6): v = 0 while it holds.

    The other forces are linearised in position and velocity (stops, damping, holder
    spring, load curve); friction then either stops the piston within the step or slides
    it on by its full value.
    """
    x_pst, v_pst, p_ch, p_amb = x[X_PST], x[V_PST], x[P_CH], d[P_AMB]
    F_other, F_max = model.piston_forces(x_pst, v_pst, p_ch, p_amb, p, load_x, load_F)
    if v_pst == 0.0 and abs(F_other) <= F_max:
        return  # stuck, and static friction still holds it: the test below without its cost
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


@kernel
def _inputs_valid(u, d):
    """The rule of ``epc_hil.plant.profile.check_inputs``, compiled: duties in [0, 1],
    U_sup >= 0, pressures and temperatures > 0, everything finite."""
    for k in range(N_VALVES):
        if not 0.0 <= u[k] <= 1.0:
            return False
    if not 0.0 <= d[U_SUP] < math.inf:
        return False
    for j in range(U_SUP + 1, d.size):
        if not 0.0 < d[j] < math.inf:
            return False
    return True


@kernel
def _advance(w, u, d):
    """Advance the state in w by the period w[DT]; returns ``model.domain_violation`` of it,
    or BAD_INPUT, with the state untouched, if u or d make no physical sense."""
    if not _inputs_valid(u, d):
        return BAD_INPUT
    x, p = w[XS:PS], w[PS:F]
    dt, n_gas, n_half = w[DT], int(w[N_GAS]), int(w[N_HALF])
    H = dt / n_gas
    h = H / (2 * n_half)
    n_load = (w.size - LOAD) // 2
    load_x, load_F = w[LOAD:LOAD + n_load], w[LOAD + n_load:]
    f, trial, mid, lin = w[F:TRIAL], w[TRIAL:MID], w[MID:LIN], w[LIN:SEEN]
    memo = w[MEMO:LOAD]
    _forget_what_changed(u, d, p, dt, w[SEEN:MEMO], memo)
    U_sup = d[U_SUP]
    moving = 0
    for k in range(N_VALVES):
        if memo[5 * k + RESTING] != 0.0:
            continue  # at rest, and nothing that could move it has changed
        if _valve_at_rest(k, x, u[k], U_sup, p, dt, f):
            memo[5 * k + RESTING] = 1.0
        elif not _valve_pinned_step(k, x, u[k], U_sup, p, dt, f, trial, memo):
            memo[5 * k + HELD_SIDE] = 0.0
            moving |= 1 << k
    for _ in range(n_gas):
        for k in range(N_VALVES):
            if moving & (1 << k):
                _valve_substeps(k, x, u[k], U_sup, p, h, n_half, True, f, trial, lin)
        for j in range(M_CH):
            mid[j] = x[j]
        for k in range(N_VALVES):
            if moving & (1 << k):
                _valve_substeps(k, x, u[k], U_sup, p, h, n_half, False, f, trial, lin)
        _gas_substep(x, mid, d, p, H, f, w[ACC])
        v_old = x[V_PST]
        _piston_substep(x, d, p, load_x, load_F, H)
        w[ACC] = (x[V_PST] - v_old) / H
    for j in range(N_STATES):
        if abs(x[j]) < TINY:
            x[j] = 0.0
    return model.domain_violation(x, p)


@kernel
def _signals(w, u, d, out):
    """``model.signals`` of the state in w: the stepper's one array in place of the four
    (x, p and the load curve) that it holds, each of which costs the call a type check."""
    n_load = (w.size - LOAD) // 2
    model.signals(w[XS:PS], u, d, w[PS:F], w[LOAD:LOAD + n_load], w[LOAD + n_load:], out)


key_caches_on(globals(), model, P, state)


class RealTimeStepper(Stepper):
    """Fixed-step compiled solver: each ``advance`` is one call of a bounded amount of work.

    ``valve_step`` and ``gas_step`` bound the valve and chamber substeps; a period is cut
    into equal substeps no longer than these. Pass ``u`` and ``d`` as float64 arrays.
    ``x`` and ``p`` are live views of the kernel's work vector: copy ``x`` to keep it;
    assigning either copies the values in. Write faults into ``p`` as they come; change the
    state only by assigning ``x`` or by ``reset``.
    """

    def __init__(self, params: Params, x0: np.ndarray, t0: float = 0.0,
                 valve_step: float = VALVE_STEP, gas_step: float = GAS_STEP):
        if not (valve_step > 0.0 and gas_step > 0.0):
            raise ConfigError(f"valve_step and gas_step must be positive, got {valve_step}, {gas_step}")
        self.params = params
        self.valve_step, self.gas_step = float(valve_step), float(gas_step)
        n_load = len(params.load_x)
        self._work = np.zeros(LOAD + 2 * n_load)
        self._x, self._p = self._work[XS:PS], self._work[PS:F]
        self._p[:] = params.p
        self._work[LOAD:LOAD + n_load] = params.load_x
        self._work[LOAD + n_load:] = params.load_F
        self._dt = None
        self._u = self._d = None  # the inputs of the last call, while the entry points take them
        self._signals_kernel, self._advance_kernel = _signals, _advance
        self._rows = iter(())  # the rows of a block of signal vectors, each handed out once
        self.reset(x0, t0)

    @property
    def x(self) -> np.ndarray:
        return self._x

    @x.setter
    def x(self, value) -> None:
        self._x[:] = value
        self._work[MEMO:LOAD] = 0.0  # what the valves' modes learnt was about the old state
        self._work[ACC] = 0.0

    @property
    def p(self) -> np.ndarray:
        return self._p

    @p.setter
    def p(self, value) -> None:
        self._p[:] = value

    def reset(self, x0: np.ndarray, t0: float = 0.0) -> None:
        x = np.asarray(x0, dtype=float)
        if x.shape != (N_STATES,):
            raise ConfigError(f"x0 must have {N_STATES} states, got shape {x.shape}")
        self.x, self.t = x, float(t0)
        model.check_domain(self._x, self.t, self._p)

    def substeps(self, dt: float) -> tuple[int, int]:
        """(gas substeps, valve substeps) of a period dt."""
        n_gas = max(1, math.ceil(dt / self.gas_step - 1e-9))
        n_half = max(1, math.ceil(dt / n_gas / (2.0 * self.valve_step) - 1e-9))
        return n_gas, 2 * n_half * n_gas

    def signals(self, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        if u is not self._u or d is not self._d:
            u, d = self._inputs(u, d)
        out = next(self._rows, None)
        if out is None:
            self._rows = iter(np.empty((SIGNAL_ROWS, state.N_SIGNALS)))
            out = next(self._rows)
        self._signals_kernel(self._work, u, d, out)
        return out

    def advance(self, u: np.ndarray, d: np.ndarray, dt: float) -> None:
        if dt != self._dt:
            self._set_period(dt)
        if u is not self._u or d is not self._d:
            u, d = self._inputs(u, d)
        code = self._advance_kernel(self._work, u, d)
        if code == BAD_INPUT:
            check_inputs(u, d, f"advance at t = {self.t:.6f} s")
        self.t += dt
        if code != model.DOMAIN_OK:
            model.check_domain(self._x, self.t, self._p)

    def _inputs(self, u, d) -> tuple[np.ndarray, np.ndarray]:
        """u and d as the kernels take them, and the compiled code that takes them.

        Two float64 vectors that own their memory go to the kernels' compiled entry points and
        are kept: while the same two arrays come back (the loop's d every period, its u until
        a command brings other duties), the calls skip numba's dispatch, which types every
        argument anew on every call at about the cost of the signals kernel itself. (An array
        keeps its type unless its dtype or shape is reassigned in place, which nothing here
        does.) A view is not kept, as that would keep the array it views alive (a table of
        commands, one row per call). Anything else goes through the dispatch: a list as a
        float64 array (compiled without reference counting, the kernels cannot take Python
        lists), an array of another type or layout, or a view, as it is."""
        if u.__class__ is not _NDARRAY or d.__class__ is not _NDARRAY:  # a list, say
            self._u = self._d = None  # not kept: a list may change in place
            self._signals_kernel, self._advance_kernel = _signals, _advance
            return np.asarray(u, dtype=float), np.asarray(d, dtype=float)
        if _vector(u) and _vector(d):
            self._u, self._d = u, d
            self._signals_kernel, self._advance_kernel = _entry_points()
        else:
            self._u = self._d = None
            self._signals_kernel, self._advance_kernel = _signals, _advance
        return u, d

    def _set_period(self, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"the period must be a positive time, got {dt!r}")
        n_gas, n_valve = self.substeps(dt)
        self._work[DT], self._work[N_GAS], self._work[N_HALF] = dt, n_gas, n_valve // (2 * n_gas)
        self._dt = dt


def _vector(a: np.ndarray) -> bool:
    return a.base is None and a.dtype == _FLOAT64 and a.ndim == 1 and a.flags.c_contiguous and a.flags.aligned


_ENTRY_POINTS: tuple = ()


def _entry_points() -> tuple:
    """The compiled entry points of ``_signals`` and ``_advance`` for float64 vectors (the work
    vector, u, d, and the signals' out), loaded on first use (from numba's cache)."""
    global _ENTRY_POINTS
    if not _ENTRY_POINTS:
        vector = numba.types.float64[::1]
        _ENTRY_POINTS = (_signals.compile((vector,) * 4), _advance.compile((vector,) * 3))
    return _ENTRY_POINTS
