"""Simulation traces (time, states, signals; CSV with units) and the error measure of eqs. (83)-(86)."""

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from epc_hil.errors import ConfigError
from epc_hil.files import Output, read_text
from epc_hil.plant.state import (
    N_SIGNALS, N_STATES, OUTPUT_NAMES, SIGNAL_NAMES, SIGNAL_UNITS, STATE_NAMES, STATE_UNITS, VALVES,
)

# Signals that are not states go after the states in a CSV (the outputs are states already).
_EXTRA = tuple(j for j, name in enumerate(SIGNAL_NAMES) if name not in STATE_NAMES)
_FROM_STATE = tuple((j, STATE_NAMES.index(name))
                    for j, name in enumerate(SIGNAL_NAMES) if name in STATE_NAMES)
HEADER = (("t [s]",) + tuple(f"{n} [{u}]" for n, u in zip(STATE_NAMES, STATE_UNITS))
          + tuple(f"{SIGNAL_NAMES[j]} [{SIGNAL_UNITS[j]}]" for j in _EXTRA))

# Table 8 measurement range of each output: the normaliser when the reference output is
# identically zero (an undriven valve), so that a spurious signal still counts as error.
OUTPUT_RANGE = {"i_sl": 4.0, "i_bl": 4.0, "i_se": 4.0, "i_be": 4.0, "p_ch": 16e5, "x_pst": 0.04}


@dataclasses.dataclass(frozen=True)
class Trace:
    t: np.ndarray  # (n,) s
    x: np.ndarray  # (n, 16) states, STATE_NAMES order
    s: np.ndarray  # (n, N_SIGNALS) signals, SIGNAL_NAMES order

    state_names, state_units = STATE_NAMES, STATE_UNITS
    signal_names, signal_units = SIGNAL_NAMES, SIGNAL_UNITS

    def __post_init__(self):
        n = len(self.t)
        if self.x.shape != (n, N_STATES) or self.s.shape != (n, N_SIGNALS):
            raise ConfigError("trace: t, x and s must have the same number of rows")

    def column(self, name: str) -> np.ndarray:
        """A state or signal by name."""
        if name in STATE_NAMES:
            return self.x[:, STATE_NAMES.index(name)]
        return self.s[:, SIGNAL_NAMES.index(name)]

    @property
    def y(self) -> np.ndarray:
        """The outputs of eq. (54), (n, 6)."""
        return self.s[:, : len(OUTPUT_NAMES)]

    def write_csv(self, path, option: str = "--out") -> None:
        """Write the CSV through ``epc_hil.files.Output``: all of it, or an earlier file kept."""
        out = Output(path, option)
        try:
            with open(out.temp, "w", newline="") as f:
                writer = csv.writer(f)
                writer.writerow(HEADER)
                rows = np.column_stack([self.t, self.x, self.s[:, list(_EXTRA)]])
                writer.writerows([repr(float(v)) for v in row] for row in rows)
        except OSError as exc:
            out.discard()
            raise out.fail(exc) from None
        out.commit()

    @classmethod
    def read_csv(cls, path) -> "Trace":
        path = Path(path)
        rows = list(csv.reader(read_text(path, "trace").splitlines()))
        if not rows or tuple(c.strip() for c in rows[0]) != HEADER:
            raise ConfigError(f"{path}: not a trace: the header must be {','.join(HEADER)}")
        try:
            data = np.array([[float(v) for v in row] for row in rows[1:]], dtype=float)
        except ValueError:
            bad = next(n for n, row in enumerate(rows[1:], 1) if not _numbers(row))
            raise ConfigError(f"{path}: row {bad}: not all numbers") from None
        if data.ndim != 2 or data.shape[1] != len(HEADER):
            raise ConfigError(f"{path}: every row needs {len(HEADER)} values")
        s = np.empty((len(data), N_SIGNALS))
        s[:, list(_EXTRA)] = data[:, 1 + N_STATES:]
        for j, k in _FROM_STATE:
            s[:, j] = data[:, 1 + k]
        return cls(data[:, 0], data[:, 1 : 1 + N_STATES], s)


def _numbers(row) -> bool:
    try:
        [float(v) for v in row]
    except ValueError:
        return False
    return True


@dataclasses.dataclass(frozen=True)
class ErrorMeasure:
    e: dict  # output name -> e_kj of eq. (83)
    partial: float  # eq. (85)


def error_measure(ref: Trace, test: Trace) -> ErrorMeasure:
    """Relative RMS error of each output of ``test`` against ``ref`` (eqs. 83-85).

    e_kj = sqrt((1/T) int ((y_ref - y) / mean(y_ref))^2 dt), mean = integral mean of |y_ref| over
    the reference's span; ``test`` is interpolated linearly onto the reference's instants.
    """
    t = ref.t
    if len(t) < 2 or test.t[0] > t[0] or test.t[-1] < t[-1]:
        raise ConfigError("error measure: the test trace must cover the reference's time span")
    e = {name: relative_rms(t, ref.y[:, j], test.t, test.y[:, j], OUTPUT_RANGE[name])
         for j, name in enumerate(OUTPUT_NAMES)}
    return ErrorMeasure(e, partial(e.values()))


def relative_rms(t, y_ref, t_test, y_test, full_scale: float) -> float:
    """e_kj of eqs. (83)-(84) for one output: the RMS of (y_ref - y) over the reference's
    span, relative to the integral mean of |y_ref| (``full_scale`` where that is 0); ``y_test``
    is interpolated linearly onto the reference's instants ``t``."""
    span = t[-1] - t[0]
    y = np.interp(t, t_test, y_test)
    scale = np.trapezoid(np.abs(y_ref), t) / span or full_scale
    return math.sqrt(np.trapezoid(((y_ref - y) / scale) ** 2, t) / span)


def partial(errors) -> float:
    """The partial error of a case, eq. (85): the root of the sum of its squared output errors."""
    return math.sqrt(sum(v * v for v in errors))


def total(partials) -> float:
    """The total error over n cases, eq. (86): sqrt of the mean squared partial error."""
    partials = list(partials)
    return math.sqrt(sum(v * v for v in partials) / len(partials))


def valve_delays(trace: Trace, profile, x_seat, x_full) -> dict:
    """Opening and closing delays of each valve's first pulse in ``profile``.

    Opening: from the duty's rise until the armature reaches full stroke ``x_full[k]``;
    closing: from its fall until the armature is back on the seat ``x_seat[k]``, only for a
    valve whose armature left the seat during the pulse. None when the trace ends first (or,
    for opening, when the valve never reaches full stroke); valves never driven are left out.
    """
    delays = {"open": {}, "close": {}}
    for k, valve in enumerate(VALVES):
        on = np.flatnonzero(profile.u[:, k] > 0.0)
        if len(on) == 0:
            continue
        t_on = profile.t[on[0]]
        off = np.flatnonzero((profile.u[:, k] == 0.0) & (profile.t > t_on))
        x = trace.column(f"x_{valve}")
        delays["open"][valve] = _first_after(trace.t, t_on, x >= x_full[k])
        t_off = profile.t[off[0]] if len(off) else np.inf
        lifted = np.any((trace.t >= t_on) & (trace.t <= t_off) & (x > x_seat[k]))
        if len(off) and lifted:
            delays["close"][valve] = _first_after(trace.t, t_off, x <= x_seat[k])
    return delays


def _first_after(t, t0, condition):
    hits = np.flatnonzero((t >= t0) & condition)
    return float(t[hits[0]] - t0) if len(hits) else None
