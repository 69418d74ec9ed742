"""Piston position tracking with the four on/off valves.

The valves are switching valves: a duty cycle either pulls the armature in or it does not, so
the controller chooses which valves are open, never a flow in between. It opens the load valves
to move the piston out (more chamber pressure against the disc spring) and the exhaust valves to
let it back; the small ones for fine moves, the big ones as well for fast moves (with hysteresis,
so that a set-point moving faster than the small valve alone does not chatter the big one); and
all closed inside a dead band, where the piston's friction holds it, unless the piston is behind
a set-point that moves on. A piston at rest moves only once the
pressure has crossed the friction band (Table 6), which a small valve alone takes long to do
after a reversal; so when the piston stays still with a valve open, the big one helps it break
away. An open valve gets the full duty to pull in, then a lower hold duty (peak and hold)
corrected for the sensed supply voltage.

With the clutch's static characteristic (``epc_hil.ecu.characteristic``) and the chamber
pressure, the error is taken at where the piston will come to rest once the valves close,
not at its position: on a diaphragm spring's falling branch that is millimetres ahead, so the
valves close, or the exhaust opens, before the set-point; and a piston at rest gets the big
valve for the pressure it still has to go, not for the distance. The calibration's friction
is nominal: a piston that stands still with every valve closed where the characteristic says
it would move on (more friction than calibrated, an older actuator) shows that it is more, and
the controller takes that friction from then on.
"""

from dataclasses import astuple, dataclass, fields

import numpy as np

from epc_hil.ecu import characteristic
from epc_hil.ecu.characteristic import Characteristic, _band_at, _holding_mu, _rest, _to_go
from epc_hil.errors import ConfigError
from epc_hil.jit import kernel, key_caches_on
from epc_hil.plant.state import VALVES

SL, BL, SE, BE = (VALVES.index(v) for v in ("sl", "bl", "se", "be"))
U_NOMINAL = 24.0  # V, eq. (81): the supply the hold duty is stated for


@dataclass(frozen=True)
class ControlParams:
    """Tuning of the position tracker, SI units."""

    band_stop: float = 0.2e-3  # m: inside it, a moving piston gets all valves closed
    band_start: float = 0.5e-3  # m: outside it, a held piston starts moving again
    band_big: float = 1.0e-3  # m: beyond it, the big valve of the direction opens as well
    band_brake: float = 1.0e-3  # m: a moving piston headed this far past gets the other direction's valves
    band_big_off: float = 0.3e-3  # m: an open big valve closes only inside it
    t_lead: float = 0.015  # s: the error is taken at the position predicted this far ahead
    t_flow: float = 0.02  # s: a closing valve still passes the air of this long at its flow
    dp_fine: float = 0.2e5  # Pa: this close to where friction lets go, no big valve to break away
    dp_big: float = 0.35e5  # Pa: with the characteristic, a piston at rest gets the big valve
    # while the pressure has more than this to go before it moves all the way
    v_still: float = 2e-3  # m/s: slower than this, the piston counts as standing still
    t_breakaway: float = 0.05  # s: standing still this long with a valve open brings the big one in,
    # and this long after the air stopped flowing, short of the predicted rest, raises the friction
    tau_v: float = 0.01  # s: low-pass time constant of the velocity estimate
    md_peak: float = 1.0  # duty that pulls an armature in
    t_peak: float = 0.02  # s: how long the pull-in duty lasts after a valve opens
    md_hold: float = 0.7  # duty that holds an armature open at U_NOMINAL

    def __post_init__(self):
        if not 0 < self.band_stop <= self.band_start < self.band_big:
            raise ConfigError("need 0 < band_stop <= band_start < band_big")
        if self.band_brake < self.band_start:
            raise ConfigError("need band_brake >= band_start")
        if not 0 <= self.band_big_off <= self.band_big:
            raise ConfigError("need 0 <= band_big_off <= band_big")
        if not (0 < self.md_hold <= self.md_peak <= 1):
            raise ConfigError("need 0 < md_hold <= md_peak <= 1")
        if self.t_lead < 0 or self.tau_v <= 0 or self.t_peak < 0 or self.t_breakaway < 0:
            raise ConfigError("t_lead, t_peak and t_breakaway must be >= 0, tau_v > 0")


# Where the compiled period step finds ControlParams' fields in its array of them (``astuple``).
_FIELDS = [f.name for f in fields(ControlParams)]
(BAND_STOP, BAND_START, BAND_BIG, BAND_BRAKE, BAND_BIG_OFF, T_LEAD, T_FLOW, DP_FINE, DP_BIG, V_STILL, T_BREAKAWAY,
 MD_PEAK, T_PEAK, MD_HOLD) = (_FIELDS.index(name) for name in (
    "band_stop", "band_start", "band_big", "band_brake", "band_big_off", "t_lead", "t_flow", "dp_fine", "dp_big",
    "v_still", "t_breakaway", "md_peak", "t_peak", "md_hold"))
# The tracker's state between periods, one array that the compiled period step updates in place
# (NaN: none yet): the previous call's (t, x_set), the set-point's speed, whether the piston is
# moving, since when it stands still with a valve open, the latched big valve's direction, whether
# it was opened at rest, when a valve was last open, the last prediction, when each open valve opened.
SET_T, SET_X, V_SET, MOVING, STILL_SINCE, BIG, BIG_AT_REST, LAST_OPEN, AHEAD, OPENED_AT = range(10)
N_STATE = OPENED_AT + len(VALVES)
# Where the clutch's calibration starts in the array of the tuning's fields that the compiled
# code takes (``PositionController._p``): its five numbers, then its three columns.
CLUTCH = len(_FIELDS)
_NO_CLUTCH = (np.empty(0), np.empty(0), np.empty(0), 0.0, 0.0, 0.0, 0.0, 0.0)  # ``Characteristic.table`` of none


class PositionController:
    """Chooses the open valves from the position error and drives them with peak-and-hold PWM.

    Each period's decision is compiled (numba): the valve choice, the prediction and the duties
    in one call over the state array and one array of the tuning and the clutch's calibration,
    with the characteristic's walks inlined. It allocates nothing and works in the arrays
    passed in, so it is compiled without reference counting (``jit.kernel``).
    """

    def __init__(self, params: ControlParams = ControlParams(), clutch: Characteristic | None = None):
        self.params = params
        self.clutch = clutch
        self._p_prev: float | None = None
        self._tp_prev = 0.0
        self.dp_est = 0.0  # Pa/s: the chamber pressure's rate
        self._x_prev: float | None = None
        self._t_prev = 0.0
        self.v_est = 0.0
        self._s = np.full(N_STATE, np.nan)
        self._s[[V_SET, MOVING, BIG, BIG_AT_REST]] = 0.0
        self._s[LAST_OPEN] = -np.inf
        self._open = np.zeros(len(VALVES), dtype=bool)  # the compiled step's choice, before its duties
        # Load the compiled code now, on a scratch state, not at a real-time run's first period.
        _command(self._s.copy(), self._p, self._open.copy(), np.zeros(len(VALVES)), 0.0, 0.0, 0.0, np.nan,
                 U_NOMINAL, 0.0, 0.0)
        _duties(self._s.copy(), self._p, np.zeros(len(VALVES)), 0.0, self._open, U_NOMINAL)
        _release(self._s.copy())

    @property
    def clutch(self) -> Characteristic | None:
        return self._clutch

    @clutch.setter
    def clutch(self, clutch: Characteristic | None) -> None:
        self._clutch = clutch
        # What the compiled code takes, in one array (each argument of a compiled call costs
        # its unboxing): the tuning (ControlParams' fields), then the calibration from CLUTCH on.
        xs, F_net, per_c, *numbers = _NO_CLUTCH if clutch is None else clutch.table
        self._p = np.concatenate((astuple(self.params), numbers, xs, F_net, per_c))

    def _take_mu(self, mu: float) -> None:
        """The friction coefficient the compiled step found (``Characteristic.holding``)."""
        if self._clutch is not None and mu != self._clutch.mu:
            self.clutch = self._clutch.with_mu(mu)

    @property
    def v_set(self) -> float:
        """How fast the set-point moves."""
        return float(self._s[V_SET])

    @property
    def x_ahead(self) -> float:
        """The last prediction of where the piston is headed (``ahead``); NaN before one."""
        return float(self._s[AHEAD])

    def observe(self, t: float, x_pst: float) -> None:
        """Take a fresh position sample: it updates the velocity estimate."""
        if self._x_prev is not None and t > self._t_prev:
            self.v_est = _filtered_rate(self.v_est, self._x_prev, x_pst, t - self._t_prev, self.params.tau_v)
        self._x_prev, self._t_prev = x_pst, t

    def observe_pressure(self, t: float, p_ch: float) -> None:
        """Take a fresh chamber pressure sample: it updates the pressure rate estimate."""
        if self._p_prev is not None and t > self._tp_prev:
            self.dp_est = _filtered_rate(self.dp_est, self._p_prev, p_ch, t - self._tp_prev, self.params.tau_v)
        self._p_prev, self._tp_prev = p_ch, t

    def valves_for(self, t: float, x_set: float, x_pst: float, p_ch: float | None = None) -> np.ndarray:
        """Which valves to open at ``t`` (bool, VALVES order) to bring ``x_pst`` to ``x_set``."""
        open_ = np.zeros(len(VALVES), dtype=bool)
        self._take_mu(_valves_for(self._s, self._p, open_, t, x_set, x_pst, _nan_if_none(p_ch),
                                  self.v_est, self.dp_est))
        return open_

    def ahead(self, t: float, x_pst: float, p_ch: float | None = None) -> float:
        """Where the piston is headed (``_ahead``)."""
        x_ahead, mu = _ahead(self._s, self._p, t, x_pst, _nan_if_none(p_ch), self.v_est, self.dp_est)
        self._take_mu(mu)
        return x_ahead

    def duties(self, t: float, open_: np.ndarray, U_sup: float = U_NOMINAL) -> np.ndarray:
        """Peak-and-hold duties for the valves in ``open_``; closed valves get 0."""
        md = np.zeros(len(VALVES))
        _duties(self._s, self._p, md, t, np.asarray(open_, dtype=bool), U_sup)
        return md

    def command(self, t: float, x_set: float, x_pst: float, p_ch: float | None = None,
                U_sup: float = U_NOMINAL) -> np.ndarray:
        """The duties of ``valves_for`` at ``t``, in one compiled call."""
        md = np.zeros(len(VALVES))
        self._take_mu(_command(self._s, self._p, self._open, md, t, x_set, x_pst, _nan_if_none(p_ch), U_sup,
                               self.v_est, self.dp_est))
        return md

    def release(self) -> np.ndarray:
        """Close every valve and forget the motion state; returns the all-zero duties."""
        _release(self._s)
        return np.zeros(len(VALVES))


def _filtered_rate(estimate: float, before: float, now: float, dt: float, tau: float) -> float:
    """A rate estimate moved towards the rate of the last ``dt``, low-pass with time constant ``tau``."""
    weight = dt / tau
    return estimate + (weight if weight < 1.0 else 1.0) * ((now - before) / dt - estimate)  # min() costs more


def _nan_if_none(p_ch: float | None) -> float:
    return np.nan if p_ch is None else p_ch


@kernel
def _calibration(p):
    """The clutch's calibration in ``p`` (``PositionController._p``), as ``Characteristic.table``
    gives it; its columns are views."""
    A, V_d, mu, kappa, p_amb = p[CLUTCH], p[CLUTCH + 1], p[CLUTCH + 2], p[CLUTCH + 3], p[CLUTCH + 4]
    k = CLUTCH + 5
    n = (len(p) - k) // 3
    return p[k:k + n], p[k + n:k + 2 * n], p[k + 2 * n:], A, V_d, mu, kappa, p_amb


@kernel
def _ahead(s, p, t, x_pst, p_ch, v_est, dp_est):
    """(where the piston is headed, friction coefficient). Without the clutch's characteristic
    (an empty table): the position predicted ``t_lead`` ahead. With it and the chamber pressure
    (not NaN): where the piston comes to rest once the valves have closed, with the air that
    still flows in while they close (``t_flow`` after the last open command, at the rate the
    pressure changes less what the piston's motion accounts for, eq. 30)."""
    xs, F_net, per_c, A, V_d, mu, kappa, p_amb = _calibration(p)
    x_lead = x_pst + v_est * p[T_LEAD]
    x_ahead = x_lead
    if len(xs) > 0 and p_ch == p_ch:
        flow_rate = dp_est + kappa * p_ch * A * v_est / (V_d + A * x_pst)
        since_open = t - s[LAST_OPEN]
        still_flowing = max(0.0, p[T_FLOW] - since_open)
        x_rest = _rest(x_pst, p_ch + flow_rate * still_flowing, xs, F_net, per_c, A, V_d, mu, kappa, p_amb)
        if (x_rest != x_pst and abs(v_est) < p[V_STILL]
                and since_open >= p[T_FLOW] + p[T_BREAKAWAY]
                and xs[0] < x_pst < xs[-1]):
            # The air stopped flowing t_breakaway ago and the piston stays off its stops, short
            # of the rest the calibration predicts: friction holds it here. Left as it is, the
            # prediction would keep every valve closed for good.
            mu = _holding_mu(x_pst, p_ch, xs, F_net, A, mu, p_amb)
            x_rest = x_pst
        if x_rest != x_pst:
            x_ahead = x_rest
    s[AHEAD] = x_ahead
    return x_ahead, mu


@kernel
def _valves_for(s, p, open_, t, x_set, x_pst, p_ch, v_est, dp_est):
    """``PositionController.valves_for`` into ``open_``; returns the friction coefficient."""
    xs, F_net, per_c, A, V_d, mu, kappa, p_amb = _calibration(p)
    if s[SET_T] == s[SET_T] and t > s[SET_T]:
        s[V_SET] = (x_set - s[SET_X]) / (t - s[SET_T])
    s[SET_T], s[SET_X] = t, x_set
    x_ahead, mu = _ahead(s, p, t, x_pst, p_ch, v_est, dp_est)
    error = x_set - x_ahead
    band = p[BAND_STOP] if s[MOVING] != 0 else p[BAND_START]
    v_set = s[V_SET]
    if abs(v_set) >= p[V_STILL] and v_set * error > 0:
        # Behind a set-point that moves on away from it: stopping inside the band would
        # only have it fall behind again, so the piston would advance in stops and starts
        # and the small valve would switch as often as the big one.
        band = 0.0
    elif abs(v_est) >= p[V_STILL] and v_est * error < 0:
        # Headed past the set-point: the valves close, and the other direction's open only
        # for an overshoot worth braking (venting early on the clutch's falling branch),
        # not for the prediction's own error.
        band = max(band, p[BAND_BRAKE])
    open_[:] = False
    moving = abs(error) > band
    s[MOVING] = moving
    if not moving or abs(v_est) >= p[V_STILL]:
        s[STILL_SINCE] = np.nan
    elif s[STILL_SINCE] != s[STILL_SINCE]:
        s[STILL_SINCE] = t
    # The big valve has its own hysteresis: where the set-point moves faster than the small
    # valve alone can follow (the engage ramp), a single threshold would open and close it
    # each time the lag crosses band_big, in bursts of a few periods. Kept open until the
    # piston has nearly caught up, it switches a few times per ramp, each a longer stretch.
    # A reversal starts from band_big again: the latch belongs to one direction.
    direction = 1 if error > 0 else -1
    with_clutch = len(xs) > 0 and p_ch == p_ch
    if with_clutch and abs(v_est) < p[V_STILL]:
        # A piston at rest moves only once the pressure has crossed the friction band: with
        # the characteristic the big valve is for a long way to go in pressure, not in
        # position (at the band's edge on the falling branch, one period of it would carry
        # the piston millimetres past a set-point a millimetre away).
        far = abs(_to_go(x_pst, p_ch, x_set, xs, F_net, per_c, A, V_d, mu, kappa, p_amb)) > p[DP_BIG]
        s[BIG], s[BIG_AT_REST] = (direction if moving and far else 0), 1.0
    else:
        # A moving piston: by the position error. Opened at rest, the big valve is not latched.
        latched = s[BIG] == direction and s[BIG_AT_REST] == 0
        big_band = p[BAND_BIG_OFF] if latched else p[BAND_BIG]
        s[BIG], s[BIG_AT_REST] = (direction if moving and abs(error) > big_band else 0), 0.0
    if moving:
        small, big = (SL, BL) if error > 0 else (SE, BE)  # IC1: one direction only
        # Standing still with a valve open brings the big one in, unless the chamber pressure
        # is close to where friction lets go in the direction: on the falling branch, where a
        # little air moves the piston far, the last of it goes through the small valve.
        breakaway = s[STILL_SINCE] == s[STILL_SINCE] and t - s[STILL_SINCE] >= p[T_BREAKAWAY]
        if breakaway and with_clutch:
            p_in, p_out = _band_at(x_pst, xs, F_net, A, mu, p_amb)
            breakaway = (p_out - p_ch if direction > 0 else p_ch - p_in) > p[DP_FINE]
        open_[small] = True
        open_[big] = s[BIG] != 0 or breakaway
    return mu


@kernel
def _duties(s, p, md, t, open_, U_sup):
    """``PositionController.duties`` into ``md``."""
    md_hold = min(p[MD_PEAK], p[MD_HOLD] * U_NOMINAL / max(U_sup, 1.0))
    for k in range(len(open_)):
        if not open_[k]:
            s[OPENED_AT + k] = np.nan
            md[k] = 0.0
            continue
        if s[OPENED_AT + k] != s[OPENED_AT + k]:
            s[OPENED_AT + k] = t
        md[k] = p[MD_PEAK] if t - s[OPENED_AT + k] < p[T_PEAK] else md_hold
        s[LAST_OPEN] = t


@kernel
def _release(s):
    """``PositionController.release`` of the state."""
    s[OPENED_AT:] = np.nan
    s[MOVING] = s[BIG] = s[V_SET] = 0.0
    s[SET_T] = s[SET_X] = s[STILL_SINCE] = np.nan


@kernel
def _command(s, p, open_, md, t, x_set, x_pst, p_ch, U_sup, v_est, dp_est):
    """``PositionController.command``: ``_valves_for`` into ``open_``, then ``_duties`` into ``md``."""
    mu = _valves_for(s, p, open_, t, x_set, x_pst, p_ch, v_est, dp_est)
    _duties(s, p, md, t, open_, U_sup)
    return mu


key_caches_on(globals(), characteristic)
