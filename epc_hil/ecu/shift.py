"""The clutching cycle of a gear change, as a sequence of position targets.

Disengage fully (the gearbox may only shift with the clutch open), hold while the gear changes,
engage quickly up to the kiss point (the travel before the friction disc grips carries no
torque, so time spent there is lost), then slowly from the kiss point to closed (the torque
builds up here: a slow ramp is a smooth launch), and finally vent the chamber.
"""

from dataclasses import dataclass

from epc_hil.errors import ConfigError

PHASES = ("disengage", "hold", "engage-fast", "engage-slow", "vent")


@dataclass(frozen=True)
class ShiftParams:
    """Positions and times of the cycle, SI units."""

    x_open: float = 0.018  # m: fully disengaged
    x_kiss: float = 0.006  # m: the friction disc starts to grip (a property of the clutch)
    t_hold: float = 0.3  # s: the gearbox changes gear meanwhile
    t_slow: float = 0.5  # s: ramp time from the kiss point to closed
    x_reached: float = 0.6e-3  # m: a target counts as reached this close
    p_vented: float = 1.3e5  # Pa: the chamber counts as vented below this pressure

    def __post_init__(self):
        if not 0 < self.x_kiss < self.x_open:
            raise ConfigError("need 0 < x_kiss < x_open")
        if self.t_hold < 0 or self.t_slow <= 0 or self.x_reached <= 0 or self.p_vented <= 0:
            raise ConfigError("need t_hold >= 0 and t_slow, x_reached, p_vented > 0")


class GearShift:
    """One clutching cycle started at ``t0``; ``target`` advances it and says what to track."""

    def __init__(self, params: ShiftParams, t0: float):
        self.params = params
        self.phase = PHASES[0]
        self.started = {PHASES[0]: t0}  # phase -> time it began
        self.done_at: float | None = None

    @property
    def done(self) -> bool:
        return self.done_at is not None

    def __str__(self):
        ends = list(self.started.values()) + [self.done_at]
        times = "  ".join(f"{phase} {b - a:.3f} s" for phase, a, b in zip(self.started, ends, ends[1:])
                          if b is not None)
        total = f"done in {self.done_at - self.started[PHASES[0]]:.3f} s" if self.done else "unfinished"
        return f"{total}: {times}"

    def _enter(self, phase: str, t: float) -> None:
        self.phase = phase
        self.started[phase] = t

    def target(self, t: float, x_pst: float, p_ch: float) -> float | None:
        """The position set-point at ``t``, or None while the chamber is to be vented."""
        p = self.params
        since = t - self.started[self.phase]
        if self.phase == "disengage" and x_pst >= p.x_open - p.x_reached:
            self._enter("hold", t)
        elif self.phase == "hold" and since >= p.t_hold:
            self._enter("engage-fast", t)
        elif self.phase == "engage-fast" and x_pst <= p.x_kiss + p.x_reached:
            self._enter("engage-slow", t)
        elif self.phase == "engage-slow" and since >= p.t_slow and x_pst <= p.x_reached:
            self._enter("vent", t)
        elif self.phase == "vent" and p_ch <= p.p_vented and not self.done:
            self.done_at = t
        return self._setpoint(t)

    def _setpoint(self, t: float) -> float | None:
        p = self.params
        if self.phase in ("disengage", "hold"):
            return p.x_open
        if self.phase == "engage-fast":
            return p.x_kiss
        if self.phase == "engage-slow":
            ramp = min(1.0, (t - self.started["engage-slow"]) / p.t_slow)
            return p.x_kiss * (1.0 - ramp)
        return None
