"""The ECU's input monitoring, as a production controller does it.

A fault is latched: once the ECU distrusts its inputs it de-energises every valve (the valves
close, the chamber holds its air) and stays so until it is restarted, because an actuator that
resumes by itself on a flickering sensor is worse than one that stops.
"""

from dataclasses import dataclass

from epc_hil.errors import ConfigError
from epc_hil.j1939.dtc import LAMPS


@dataclass(frozen=True)
class WatchParams:
    """Limits of the input monitoring, SI units."""

    t_timeout: float = 0.05  # s: longest gap between valid frames of a watched signal
    t_startup: float = 5.0  # s: longest wait for a watched signal's first valid frame
    n_protection: int = 3  # consecutive end-to-end failures of one message that make a fault
    p_ch_min: float = 0.7e5  # Pa: below ambient's IC2 minimum (0.92e5) with margin
    p_ch_max: float = 13.0e5  # Pa: above supply's IC2 maximum (12e5) with margin
    p_over_sup: float = 0.5e5  # Pa: the chamber cannot exceed the sensed supply by more
    x_pst_min: float = -1.0e-3  # m: the piston cannot be behind its rest stop
    x_pst_max: float = 0.030  # m: nor beyond its full stroke
    # s: longest gap between the actuator's DM1s once one came: three of its 1 s cycles (J1939-73)
    t_dm1_timeout: float = 3.0

    def __post_init__(self):
        if self.t_timeout <= 0 or self.t_startup <= 0 or self.t_dm1_timeout <= 0 or self.n_protection < 1:
            raise ConfigError("need t_timeout > 0, t_startup > 0, t_dm1_timeout > 0 and n_protection >= 1")
        if not (self.p_ch_min < self.p_ch_max and self.x_pst_min < self.x_pst_max):
            raise ConfigError("need p_ch_min < p_ch_max and x_pst_min < x_pst_max")


@dataclass(frozen=True)
class LatchedFault:
    """Why the ECU stopped: ``kind`` is sensor-timeout, protection, implausible-pressure,
    implausible-position, actuator-stop or dm1-timeout."""

    kind: str
    t: float
    detail: str

    def __str__(self):
        return f"{self.kind} at t = {self.t:.3f} s: {self.detail}"


WATCHED = ("p_ch", "x_pst")  # the signals the controller cannot work without


class FaultWatch:
    """Checks every sensor value and frame the ECU receives; ``fault`` is the first one found."""

    def __init__(self, params: WatchParams, t0: float):
        self.params = params
        self.fault: LatchedFault | None = None
        self._t0 = t0
        self._last: dict[str, float] = {}  # arrival of each watched signal's newest valid frame
        self._failures: dict[str, int] = {}
        self._dm1_at: float | None = None  # arrival of the actuator's last DM1, once one came
        # (arrival, value) of the newest chamber and supply pressures, for their comparison
        self._p_ch = self._p_sup = (None, None)

    def _latch(self, kind: str, t: float, detail: str) -> None:
        if self.fault is None:
            self.fault = LatchedFault(kind, t, detail)

    def sensors(self, t: float, values: dict[str, float], message: str = "") -> None:
        """A valid frame (end-to-end check passed) carrying ``values``, SI, plant names. The
        chamber pressure is compared with the supply pressure sensed at the same instant,
        whichever frames brought them."""
        p = self.params
        self._failures[message] = 0
        p_ch, p_sup, x_pst = values.get("p_ch"), values.get("p_sup"), values.get("x_pst")
        if p_sup is not None:
            self._p_sup = (t, p_sup)
        if p_ch is not None:
            self._last["p_ch"] = t
            self._p_ch = (t, p_ch)
            if not p.p_ch_min <= p_ch <= p.p_ch_max:
                self._latch("implausible-pressure", t, f"p_ch = {p_ch:.0f} Pa outside "
                            f"[{p.p_ch_min:.0f}, {p.p_ch_max:.0f}] Pa")
        if (p_ch is not None or p_sup is not None) and self._p_ch[0] == t == self._p_sup[0]:
            p_ch, p_sup = self._p_ch[1], self._p_sup[1]
            if p.p_ch_min <= p_ch <= p.p_ch_max and p_ch > p_sup + p.p_over_sup:
                self._latch("implausible-pressure", t, f"p_ch = {p_ch:.0f} Pa above the "
                            f"supply p_sup = {p_sup:.0f} Pa")
        if x_pst is not None:
            self._last["x_pst"] = t
            if not p.x_pst_min <= x_pst <= p.x_pst_max:
                self._latch("implausible-position", t, f"x_pst = {x_pst * 1e3:.2f} mm "
                            f"outside [{p.x_pst_min * 1e3:.1f}, {p.x_pst_max * 1e3:.1f}] mm")

    def protection_error(self, t: float, message: str, why: str) -> None:
        """A frame of ``message`` failed its end-to-end check (CRC, counter or length)."""
        n = self._failures.get(message, 0) + 1
        self._failures[message] = n
        if n >= self.params.n_protection:
            self._latch("protection", t, f"{n} consecutive failed frames of {message} ({why})")

    def diagnostics(self, t: float, lamps: int, dtcs) -> None:
        """The actuator's DM1: its red stop lamp (J1939-73: a fault severe enough to stop)
        latches ``actuator-stop``; an amber warning alone does not, the sensor checks judge it."""
        if (lamps >> LAMPS["red"]) & 0b11 == 0b01:
            self._latch("actuator-stop", t, "DM1 red stop lamp on: " + ", ".join(str(d) for d in dtcs))

    def dm1_heard(self, t: float) -> None:
        """A DM1 of the actuator arrived (whatever it says)."""
        self._dm1_at = t

    def tick(self, t: float) -> None:
        """Check the timeouts at ``t``: the cyclic one once a signal has come (the bus and the
        actuator may start after the ECU), the start-up one until then."""
        p = self.params
        for name in WATCHED:
            if name in self._last:
                silent = t - self._last[name]
                if silent > p.t_timeout:
                    self._latch("sensor-timeout", t, f"no valid {name} for {silent * 1e3:.0f} ms")
            elif t - self._t0 > p.t_startup:
                self._latch("sensor-timeout", t, f"no valid {name} within {p.t_startup:g} s of start-up")
        # An actuator whose DM1 stops can no longer say that its electronics found a fault (a
        # shorted power stage): its diagnostics are lost, and the ECU stops as for a red lamp.
        # Watched only once a DM1 came: a bus without J1939 has none.
        if self._dm1_at is not None and t - self._dm1_at > p.t_dm1_timeout:
            self._latch("dm1-timeout", t, f"no DM1 from the actuator for {t - self._dm1_at:.1f} s")
