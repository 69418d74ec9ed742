"""What the ECU knows of its clutch: the static characteristic, as a clutch controller's
calibration holds it, and where the piston comes to rest if every valve closes now.

A diaphragm-spring clutch's release load rises to a maximum and then falls (docs/plant.md).
On the falling branch a piston left with its valves closed does not stop where it is: the
load gives way faster than it falls behind, and only the gas's expansion stops it, often at
the far stop. A position controller that closes its valves on arrival therefore overshoots;
one that knows the characteristic closes them (or vents) early, when the air in the chamber
is what holds the piston at the set-point.

The calibration is a table over the stroke of the net spring force the piston works against
(clutch load less the holder spring) with the piston area, dead volume and friction
coefficient of the actuator: the rest band at ``x`` is the chamber pressure range in which
friction holds the piston (``p_in(x) <= p_ch <= p_out(x)``, Table 6). With the valves
closed the chamber's gas follows the adiabat ``p V^kappa = const`` (Table 7's chamber is
effectively adiabatic), so the piston moves from ``x`` until the first position where that
pressure falls back into the rest band.

The controller asks where the piston comes to rest at every command period: the walks along
the table are compiled (numba), with the arithmetic of the array expressions they replace,
term for term and in the same order, so that the predictions stay the same to the bit.
"""

from dataclasses import dataclass, replace

import numpy as np

from epc_hil.jit import jit
from epc_hil.plant import params as P
from epc_hil.plant.state import D_NOMINAL, P_AMB

X_STEP = 0.1e-3  # m: the calibration table's spacing
MU_MAX = 0.5  # a piston held against more than this is held by a stop or misread, not by friction


@dataclass(frozen=True, eq=False)
class Characteristic:
    """The clutch's static characteristic over ``x`` (m, increasing from the engaged stop to the
    open stop): the net spring force ``F_net`` (N), piston area ``A`` (m2), dead volume ``V_d``
    (m3), friction coefficient ``mu`` and the gas's ``kappa``; pressures absolute, ``p_amb`` (Pa)."""

    x: np.ndarray
    F_net: np.ndarray
    A: float
    V_d: float
    mu: float
    kappa: float
    p_amb: float = float(D_NOMINAL[P_AMB])

    @classmethod
    def of(cls, params: "P.Params") -> "Characteristic":
        """The calibration of the actuator and clutch that ``params`` describe."""
        v = params.values
        x = np.arange(0.0, v["x_lim2_pst"] + 0.5 * X_STEP, X_STEP)
        F_load = np.interp(x, params.load_x, params.load_F)  # held flat beyond the table, as the plant
        F_net = F_load - v["c_hsp"] * (v["x_hsp0"] - x)
        return cls(x, F_net, v["A_pst"], v["V_d"], v["mu_pst"], v["kappa"])

    def __post_init__(self):
        # Per unit of the gas's p V^kappa: the pressure at each table point.
        object.__setattr__(self, "_per_c", (self.V_d + self.A * self.x) ** -self.kappa)
        # Load the compiled code now (milliseconds; seconds when it compiles), not at a
        # real-time run's first prediction.
        self.band(float(self.x[0]))
        self.rest(float(self.x[0]), self.p_amb)
        self.to_go(float(self.x[0]), self.p_amb, float(self.x[-1]))
        self.holding(float(self.x[0]), self.p_amb)

    @property
    def table(self) -> tuple:
        """What the compiled walks take of the calibration, in the order they take it."""
        return self.x, self.F_net, self._per_c, self.A, self.V_d, self.mu, self.kappa, self.p_amb

    def to_go(self, x: float, p_ch: float, x_set: float) -> float:
        """How much the chamber pressure must still rise (> 0, to move out) or fall (< 0, to move
        in) before a piston at rest at ``x`` passes every point up to ``x_set`` with the valves
        closed; 0 if it already does."""
        return _to_go(x, p_ch, x_set, *self.table)

    def band(self, x: float) -> tuple[float, float]:
        """(p_in, p_out): below p_in the piston at rest at ``x`` starts in, above p_out out."""
        return _band_at(x, self.x, self.F_net, self.A, self.mu, self.p_amb)

    def holding(self, x: float, p_ch: float) -> "Characteristic":
        """The calibration with the least friction coefficient, at least ``mu``, that holds a
        piston at rest at ``x`` with ``p_ch`` in the chamber: the piston seen standing there is
        the measurement that the nominal one is too low."""
        return self.with_mu(_holding_mu(x, p_ch, self.x, self.F_net, self.A, self.mu, self.p_amb))

    def with_mu(self, mu: float) -> "Characteristic":
        """This calibration with friction coefficient ``mu``."""
        return self if mu == self.mu else replace(self, mu=mu)

    def rest(self, x: float, p_ch: float) -> float:
        """Where a piston at ``x`` with ``p_ch`` in the chamber comes to rest with every valve
        closed (quasi-static: friction and the springs, not its inertia, stop it)."""
        return _rest(x, p_ch, *self.table)


@jit
def _band(F, A, mu, p_amb):
    """(p_in, p_out) of a piston at rest held by the net spring force ``F`` (a number or an array)."""
    return p_amb + F / (A * (1 + mu)), p_amb + F / (A * (1 - mu))


@jit
def _band_at(x, xs, F_net, A, mu, p_amb):
    """``_band`` at ``x`` of the table."""
    return _band(np.interp(x, xs, F_net), A, mu, p_amb)


@jit
def _holding_mu(x, p_ch, xs, F_net, A, mu, p_amb):
    """``Characteristic.holding``'s friction coefficient."""
    F = np.interp(x, xs, F_net)
    gauge_force = (p_ch - p_amb) * A
    if gauge_force <= 0:
        return mu
    held = max(mu, 1 - F / gauge_force, F / gauge_force - 1)
    return mu if held > MU_MAX else held


@jit
def _rest(x, p_ch, xs, F_net, per_c, A, V_d, mu, kappa, p_amb):
    """``Characteristic.rest`` along the table (``Characteristic.table``)."""
    gas = p_ch * (V_d + A * x) ** kappa  # the adiabat's p V^kappa
    p_in, p_out = _band_at(x, xs, F_net, A, mu, p_amb)
    if p_in <= p_ch <= p_out:
        return x
    n = len(xs)
    if p_ch > p_out:  # moving out: on until friction and the load hold the gas's force
        for k in range(np.searchsorted(xs, x, side="right"), n):  # the points beyond x
            beyond = (gas * per_c[k] - p_amb) * A * (1 - mu) - F_net[k]  # > 0 where it still moves out
            if beyond <= 0:
                if k == 0:
                    return xs[k]
                before = (gas * per_c[k - 1] - p_amb) * A * (1 - mu) - F_net[k - 1]
                return _crossing(xs[k - 1], xs[k], before, beyond)
        return xs[n - 1]
    for k in range(np.searchsorted(xs, x, side="left") - 1, -1, -1):  # the points short of x
        behind = F_net[k] - (gas * per_c[k] - p_amb) * A * (1 + mu)  # > 0 where it still moves in
        if behind <= 0:
            if k == n - 1:
                return xs[k]
            before = F_net[k + 1] - (gas * per_c[k + 1] - p_amb) * A * (1 + mu)
            return _crossing(xs[k + 1], xs[k], before, behind)
    return xs[0]


@jit
def _crossing(x_before, x_at, f_before, f_at):
    """Where ``f`` (``f_at`` <= 0 at ``x_at``) reaches 0 coming from the table point before it
    in the motion, or ``x_at`` if it was not > 0 there."""
    if f_before <= 0:
        return x_at
    return x_before + (x_at - x_before) * f_before / (f_before - f_at)


@jit
def _to_go(x, p_ch, x_set, xs, F_net, per_c, A, V_d, mu, kappa, p_amb):
    """``Characteristic.to_go`` along the table (``Characteristic.table``)."""
    per_c_x = (V_d + A * x) ** -kappa  # the pressure per unit of p V^kappa at x
    lo, hi = min(x, x_set), max(x, x_set)
    out = x_set > x
    found, best = False, 0.0
    for k in range(len(xs)):
        if lo <= xs[k] <= hi:
            p_in, p_out = _band(F_net[k], A, mu, p_amb)  # the point's band
            # The pressure at x whose adiabat meets the band's edge of the direction there.
            at_x = (p_out if out else p_in) / per_c[k] * per_c_x
            if not found or (at_x > best if out else at_x < best):
                found, best = True, at_x
    if not found:
        return 0.0
    return max(0.0, best - p_ch) if out else min(0.0, best - p_ch)
