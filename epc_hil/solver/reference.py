"""The reference solver: scipy's stiff integrators at a tight tolerance, as the paper's ode15s.

One integrator runs on for as long as the inputs, disturbances and parameters stay the same;
each ``advance`` reads the state at its end from the dense output. Where the right-hand side
jumps or kinks (an end-stop contact, the friction band edge, static friction reaching its
maximum) the integrator is restarted at the crossing, so no step straddles it; a current that
the avalanche clamp drives to zero is held there (Table 2, released) until the valve is driven
again, and the piston's friction stays on the branch of its law that it started on.
"""

import numpy as np
from scipy.integrate import BDF, LSODA, Radau

from epc_hil.errors import ConfigError, SimulationError
from epc_hil.jit import jit, key_caches_on
from epc_hil.plant import model
from epc_hil.plant import params as P
from epc_hil.plant import state
from epc_hil.plant.params import Params
from epc_hil.plant.profile import check_inputs
from epc_hil.plant.state import I, N_STATES, P_AMB, P_CH, P_SUP, V_PST, X, X_PST
from epc_hil.solver.base import Stepper

METHODS = {"Radau": Radau, "BDF": BDF, "LSODA": LSODA}

# Typical magnitude of each state: atol = rtol * SCALE, and the finite-difference step base.
SCALE = np.array([2.0, 1.0, 1e-3] * 4 + [1e-3, 1e5, 0.1, 0.01])

# 4 currents, 4 seats, 4 full strokes, 2 piston stops, 2 friction band edges, the two
# pressure differences whose sign sets the direction of the load and the vent flows, and
# static friction reaching +F_max and -F_max inside the band.
N_EVENTS = 20
CURRENT_EVENTS = range(4)
BAND_TOP, BAND_BOTTOM = 14, 15  # v_pst - v_stick, v_pst + v_stick
STICK_EVENTS = (18, 19)  # F_other + m v / tau - F_max, F_other + m v / tau + F_max
_T_SAME = 1e-12  # s: root resolution; roots this close to a restart belong to the restart


class IntegratorError(SimulationError):
    """The reference integrator could not continue (the message names the time and cause)."""


@jit
def event_values(x, d, p, load_x, load_F, g):
    """Functions whose zero crossings mark a jump in the right-hand side or its slope, into ``g``.

    Where a flow reverses, the rate of p_ch has a kink: the gas crossing changes from the
    upstream temperature of one side to that of the other (and with reverse flow off, the
    flow stops). Both are pressure differences across every valve of a side, whatever its
    stroke, so the sides' crossings are located once for all of their valves.

    Inside the stick band static friction is ``F_other + m v / tau`` clipped to +-F_max
    (``model.friction_force``): where it reaches its maximum the piston's acceleration has a
    kink (its slope in v jumps from -1/tau to the other forces' damping over m). At a rest
    against a stop under a small gauge pressure the piston creeps a few nm/s from it, inside
    the integrator's own tolerance; unmarked, Newton's iterates cross it and fail step after step.
    """
    for k in range(4):
        b = P.VALVE_BASE + k * P.N_VALVE_P
        g[k] = x[3 * k + I]
        g[4 + k] = x[3 * k + X] - p[b + P.X_LIM1]
        g[8 + k] = x[3 * k + X] - p[b + P.X_LIM2]
    g[12] = x[X_PST] - p[P.X_LIM1_PST]
    g[13] = x[X_PST] - p[P.X_LIM2_PST]
    g[14] = x[V_PST] - p[P.V_STICK]
    g[15] = x[V_PST] + p[P.V_STICK]
    g[16] = d[P_SUP] - x[P_CH]
    g[17] = x[P_CH] - d[P_AMB]
    F_other, F_max = model.piston_forces(x[X_PST], x[V_PST], x[P_CH], d[P_AMB], p, load_x, load_F)
    F_stick = model.static_friction(x[V_PST], F_other, p[P.M_PST], p[P.TAU_STICK])
    g[18] = F_stick - F_max
    g[19] = F_stick + F_max


@jit
def segment_rhs(x, u, d, p, load_x, load_F, friction, dxdt):
    """``model.rhs`` with the piston's friction held on one branch of its law (Table 6):
    ``friction`` +1 or -1 for +-F_max, 0 for static friction below its maximum."""
    model.rhs(x, u, d, p, load_x, load_F, dxdt)
    F_other, F_max = model.piston_forces(x[X_PST], x[V_PST], x[P_CH], d[P_AMB], p, load_x, load_F)
    m = p[P.M_PST]
    if friction == 0:
        F_fr = model.static_friction(x[V_PST], F_other, m, p[P.TAU_STICK])
    else:
        F_fr = friction * F_max
    dxdt[V_PST] = (F_other - F_fr) / m


@jit
def jacobian(x, u, d, p, load_x, load_F, friction, J):
    """Finite-difference Jacobian of ``segment_rhs`` into ``J`` (only Newton's iteration uses it).

    Each state is perturbed the way it is moving, so at a mode boundary the Jacobian is that of
    the mode the trajectory enters.
    """
    f0 = np.empty(N_STATES)
    f1 = np.empty(N_STATES)
    segment_rhs(x, u, d, p, load_x, load_F, friction, f0)
    xp = x.copy()
    for j in range(N_STATES):
        h = 1e-7 * max(abs(x[j]), SCALE[j])
        if f0[j] < 0.0:
            h = -h
        xp[j] = x[j] + h
        segment_rhs(xp, u, d, p, load_x, load_F, friction, f1)
        for i in range(N_STATES):
            J[i, j] = (f1[i] - f0[i]) / h
        xp[j] = x[j]


def _sides(g: np.ndarray) -> np.ndarray:
    return np.where(g >= 0.0, 1.0, -1.0)


def _friction_branch(side: np.ndarray) -> int:
    """The branch of the friction law on the events' sides: sliding or saturated +-F_max, or 0."""
    if side[BAND_TOP] > 0.0:
        return 1
    if side[BAND_BOTTOM] < 0.0:
        return -1
    if side[STICK_EVENTS[0]] > 0.0:
        return 1
    if side[STICK_EVENTS[1]] < 0.0:
        return -1
    return 0


key_caches_on(globals(), model, P, state)


class ReferenceStepper(Stepper):
    """Stiff variable-step reference (``Radau`` by default) at relative tolerance ``rtol``."""

    def __init__(self, params: Params, x0: np.ndarray, t0: float = 0.0, rtol: float = 1e-8,
                 method: str = "Radau"):
        if method not in METHODS:
            raise ConfigError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
        self.params = params
        self.p = params.p.copy()
        self.rtol = rtol
        self.atol = rtol * SCALE
        self._method = METHODS[method]
        self._g = np.empty(N_EVENTS)
        self.reset(x0, t0)

    def reset(self, x0: np.ndarray, t0: float = 0.0) -> None:
        self.x = np.array(x0, dtype=float)
        self.t = float(t0)
        self._solver = None
        model.check_domain(self.x, self.t, self.p)

    def advance(self, u: np.ndarray, d: np.ndarray, dt: float) -> None:
        u = np.asarray(u, dtype=float)
        d = np.asarray(d, dtype=float)
        if (self._solver is None or not np.array_equal(u, self._u) or not np.array_equal(d, self._d)
                or not np.array_equal(self.p, self._p)):
            check_inputs(u, d, f"advance at t = {self.t:.6f} s")
            self._start(self.t, self.x, u, d)
        t_target = self.t + dt
        while True:
            solver = self._solver
            if solver.t >= t_target and solver.t_old is not None and solver.t_old <= t_target:
                self.x = solver.dense_output()(t_target)
                break
            self._step(t_target)
            if self._solver is not solver and self._solver.t == t_target:
                self.x = self._solver.y.copy()
                break
        self.t = t_target
        model.check_domain(self.x, self.t, self.p)

    def _start(self, t0: float, x0: np.ndarray, u: np.ndarray, d: np.ndarray, crossed=None) -> None:
        """A fresh integrator from (t0, x0) with the currents that cannot flow held at zero and
        the piston's friction held on the branch of its law that holds at (t0, x0).

        ``crossed`` is the event just located at t0: at its root its function may still carry
        the sign of the side it left, so that event starts on the side it entered.
        """
        self._u, self._d, self._p = u.copy(), d.copy(), self.p.copy()
        x0 = np.array(x0, dtype=float)
        modes = [self.p[P.valve_index(k, P.PWS_MODE)] for k in range(4)]
        undriven = [(u[k] <= 0.0 or modes[k] == P.PWS_OPEN) and modes[k] != P.PWS_SHORTED
                    for k in range(4)]
        self._held = [k for k in range(4) if undriven[k] and x0[3 * k + I] <= 0.0]
        for k in self._held:
            x0[3 * k + I] = 0.0
        held_rows = [3 * k + I for k in self._held]
        p, load_x, load_F = self._p, self.params.load_x, self.params.load_F
        event_values(x0, d, p, load_x, load_F, self._g)
        self._side = _sides(self._g)
        if crossed is not None:
            event, side = crossed
            self._side[event] = side
        friction = _friction_branch(self._side)
        self._armed = np.zeros(N_EVENTS, dtype=bool)
        self._armed[4:] = True
        for k in CURRENT_EVENTS:
            self._armed[k] = undriven[k] and k not in self._held
        # Outside the band friction is +-F_max whatever static friction would be.
        in_band = self._side[BAND_TOP] < 0.0 and self._side[BAND_BOTTOM] > 0.0
        self._armed[list(STICK_EVENTS)] = in_band

        def fun(t, y):
            dxdt = np.empty(N_STATES)
            segment_rhs(y, u, d, p, load_x, load_F, friction, dxdt)
            dxdt[held_rows] = 0.0
            return dxdt

        def jac(t, y):
            J = np.empty((N_STATES, N_STATES))
            jacobian(y, u, d, p, load_x, load_F, friction, J)
            J[held_rows, :] = 0.0
            return J

        self._solver = self._method(fun, t0, x0, np.inf, rtol=self.rtol, atol=self.atol, jac=jac)
        self._t_started = t0

    def _step(self, t_target: float) -> None:
        solver = self._solver
        message = solver.step()
        if solver.status == "failed":
            raise IntegratorError(f"reference integrator failed at t = {solver.t:.6f} s: {message}")
        model.check_domain(solver.y, solver.t, self._p)
        g_old = self._g.copy()
        event_values(solver.y, self._d, self._p, self.params.load_x, self.params.load_F, self._g)
        side = _sides(self._g)
        crossed = self._armed & (side != self._side)
        # A crossing already on the far side at the step's start happened at the restart itself.
        settled = crossed & (_sides(g_old) != self._side)
        self._side[settled] = side[settled]
        crossed &= ~settled
        if not crossed.any():
            return
        sol = solver.dense_output()
        roots = {e: self._root(sol, e, solver.t_old, solver.t) for e in np.flatnonzero(crossed)}
        if solver.t_old == self._t_started:
            # A root at the integrator's start is the crossing it was started at: no jump ahead.
            for e in [e for e, t_e in roots.items() if t_e - solver.t_old <= _T_SAME]:
                self._side[e] = side[e]
                del roots[e]
            if not roots:
                return
        event, t_e = min(roots.items(), key=lambda item: item[1])
        if t_e >= t_target:
            self._start(t_target, sol(t_target), self._u, self._d)
            return
        x_e = sol(t_e)
        if event in CURRENT_EVENTS:
            x_e[3 * event + I] = 0.0
        self._start(t_e, x_e, self._u, self._d, crossed=(event, side[event]))

    def _root(self, sol, event: int, t_a: float, t_b: float) -> float:
        """The first instant in [t_a, t_b] at which ``event`` is on its new side (bisection)."""
        g = np.empty(N_EVENTS)
        old_side = self._side[event]
        load_x, load_F = self.params.load_x, self.params.load_F

        def on_old_side(t):
            event_values(sol(t), self._d, self._p, load_x, load_F, g)
            return (1.0 if g[event] >= 0.0 else -1.0) == old_side

        if not on_old_side(t_a):
            return t_a
        while t_b - t_a > _T_SAME:
            t_m = 0.5 * (t_a + t_b)
            if t_m in (t_a, t_b):
                break
            if on_old_side(t_m):
                t_a = t_m
            else:
                t_b = t_m
        return t_b
