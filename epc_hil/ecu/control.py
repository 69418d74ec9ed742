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

from dataclasses import dataclass

import numpy as np

from epc_hil.ecu.characteristic import Characteristic
from epc_hil.errors import ConfigError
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


class PositionController:
    """Chooses the open valves from the position error and drives them with peak-and-hold PWM."""

    def __init__(self, params: ControlParams = ControlParams(), clutch: Characteristic | None = None):
        self.params = params
        self.clutch = clutch
        self._p_prev: float | None = None
        self._tp_prev = 0.0
        self.dp_est = 0.0  # Pa/s: the chamber pressure's rate
        self._last_open = -np.inf  # when a valve was last commanded open
        self._x_prev: float | None = None
        self._t_prev = 0.0
        self.v_est = 0.0
        self._moving = False
        self._big = 0  # direction (+1 out, -1 in) whose big valve is open for the error, or 0
        self._big_at_rest = False  # it was opened for the pressure to go, the piston at rest
        self._set_prev: tuple[float, float] | None = None  # (t, x_set) of the previous call
        self.v_set = 0.0  # how fast the set-point moves
        self._still_since: float | None = None  # a valve is open but the piston does not move
        self._opened_at: list[float | None] = [None] * len(VALVES)  # when each open valve was opened

    def observe(self, t: float, x_pst: float) -> None:
        """Take a fresh position sample: it updates the velocity estimate."""
        if self._x_prev is not None and t > self._t_prev:
            self.v_est = self._filtered_rate(self.v_est, self._x_prev, x_pst, t - self._t_prev)
        self._x_prev, self._t_prev = x_pst, t

    def observe_pressure(self, t: float, p_ch: float) -> None:
        """Take a fresh chamber pressure sample: it updates the pressure rate estimate."""
        if self._p_prev is not None and t > self._tp_prev:
            self.dp_est = self._filtered_rate(self.dp_est, self._p_prev, p_ch, t - self._tp_prev)
        self._p_prev, self._tp_prev = p_ch, t

    def _filtered_rate(self, estimate: float, before: float, now: float, dt: float) -> float:
        """A rate estimate moved towards the rate of the last ``dt``, low-pass with ``tau_v``."""
        return estimate + min(1.0, dt / self.params.tau_v) * ((now - before) / dt - estimate)

    def valves_for(self, t: float, x_set: float, x_pst: float, p_ch: float | None = None) -> np.ndarray:
        """Which valves to open at ``t`` (bool, VALVES order) to bring ``x_pst`` to ``x_set``."""
        p = self.params
        if self._set_prev is not None and t > self._set_prev[0]:
            self.v_set = (x_set - self._set_prev[1]) / (t - self._set_prev[0])
        self._set_prev = (t, x_set)
        error = x_set - self.ahead(t, x_pst, p_ch)
        band = p.band_stop if self._moving else p.band_start
        if abs(self.v_set) >= p.v_still and self.v_set * error > 0:
            # Behind a set-point that moves on away from it: stopping inside the band would
            # only have it fall behind again, so the piston would advance in stops and starts
            # and the small valve would switch as often as the big one.
            band = 0.0
        elif abs(self.v_est) >= p.v_still and self.v_est * error < 0:
            # Headed past the set-point: the valves close, and the other direction's open only
            # for an overshoot worth braking (venting early on the clutch's falling branch),
            # not for the prediction's own error.
            band = max(band, p.band_brake)
        open_ = np.zeros(len(VALVES), dtype=bool)
        self._moving = abs(error) > band
        if not self._moving or abs(self.v_est) >= p.v_still:
            self._still_since = None
        elif self._still_since is None:
            self._still_since = t
        # The big valve has its own hysteresis: where the set-point moves faster than the small
        # valve alone can follow (the engage ramp), a single threshold would open and close it
        # each time the lag crosses band_big, in bursts of a few periods. Kept open until the
        # piston has nearly caught up, it switches a few times per ramp, each a longer stretch.
        # A reversal starts from band_big again: the latch belongs to one direction.
        direction = 1 if error > 0 else -1
        if self.clutch is not None and p_ch is not None and abs(self.v_est) < p.v_still:
            # A piston at rest moves only once the pressure has crossed the friction band: with
            # the characteristic the big valve is for a long way to go in pressure, not in
            # position (at the band's edge on the falling branch, one period of it would carry
            # the piston millimetres past a set-point a millimetre away).
            far = abs(self.clutch.to_go(x_pst, p_ch, x_set)) > p.dp_big
            self._big, self._big_at_rest = (direction if self._moving and far else 0), True
        else:
            # A moving piston: by the position error. Opened at rest, the big valve is not latched.
            latched = self._big == direction and not self._big_at_rest
            big_band = p.band_big_off if latched else p.band_big
            self._big, self._big_at_rest = (direction if self._moving and abs(error) > big_band else 0), False
        if self._moving:
            small, big = (SL, BL) if error > 0 else (SE, BE)  # IC1: one direction only
            breakaway = (self._still_since is not None and t - self._still_since >= p.t_breakaway
                         and self._far_from_breaking_away(x_pst, p_ch, direction))
            open_[small] = True
            open_[big] = self._big != 0 or breakaway
        return open_

    def _far_from_breaking_away(self, x_pst: float, p_ch: float | None, direction: int) -> bool:
        """Whether the chamber pressure has far to go before friction lets the piston go in
        ``direction`` (always, without the characteristic): on the falling branch, where a
        little air moves the piston far, the last of it goes through the small valve."""
        if self.clutch is None or p_ch is None:
            return True
        p_in, p_out = self.clutch.band(x_pst)
        return (p_out - p_ch if direction > 0 else p_ch - p_in) > self.params.dp_fine

    def ahead(self, t: float, x_pst: float, p_ch: float | None = None) -> float:
        """Where the piston is headed. Without the clutch's characteristic: the position
        predicted ``t_lead`` ahead. With it and the chamber pressure: where the piston comes to
        rest once the valves have closed, with the air that still flows in while they close
        (``t_flow`` after the last open command, at the rate the pressure changes less what the
        piston's motion accounts for, eq. 30)."""
        c = self.clutch
        x_lead = x_pst + self.v_est * self.params.t_lead
        if c is None or p_ch is None:
            return x_lead
        flow_rate = self.dp_est + c.kappa * p_ch * c.A * self.v_est / (c.V_d + c.A * x_pst)
        since_open = t - self._last_open
        still_flowing = max(0.0, self.params.t_flow - since_open)
        x_rest = c.rest(x_pst, p_ch + flow_rate * still_flowing)
        if (x_rest != x_pst and abs(self.v_est) < self.params.v_still
                and since_open >= self.params.t_flow + self.params.t_breakaway
                and c.x[0] < x_pst < c.x[-1]):
            # The air stopped flowing t_breakaway ago and the piston stays off its stops, short
            # of the rest the calibration predicts: friction holds it here. Left as it is, the
            # prediction would keep every valve closed for good.
            self.clutch = c = c.holding(x_pst, p_ch)
            x_rest = x_pst
        return x_lead if x_rest == x_pst else x_rest

    def duties(self, t: float, open_: np.ndarray, U_sup: float = U_NOMINAL) -> np.ndarray:
        """Peak-and-hold duties for the valves in ``open_``; closed valves get 0."""
        p = self.params
        md_hold = min(p.md_peak, p.md_hold * U_NOMINAL / max(U_sup, 1.0))
        md = [0.0] * len(VALVES)
        # Four valves: a loop over Python scalars costs less than the array expressions would.
        for k, is_open in enumerate(open_.tolist()):
            if not is_open:
                self._opened_at[k] = None
                continue
            if self._opened_at[k] is None:
                self._opened_at[k] = t
            md[k] = p.md_peak if t - self._opened_at[k] < p.t_peak else md_hold
            self._last_open = t
        return np.array(md)

    def release(self) -> np.ndarray:
        """Close every valve and forget the motion state; returns the all-zero duties."""
        self._opened_at = [None] * len(VALVES)
        self._moving = False
        self._big = 0
        self._set_prev, self.v_set = None, 0.0
        self._still_since = None
        return np.zeros(len(VALVES))
