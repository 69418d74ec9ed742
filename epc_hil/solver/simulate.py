"""Drive any ``Stepper`` over an input profile into a ``Trace``; read profiles from files.

Profile files give the duties and disturbances in SI units, each row or segment starting at
time ``t``:

- CSV: header ``t [s],md_sl,md_bl,md_se,md_be`` and optionally any of ``U_sup [V]``,
  ``p_sup [Pa]``, ``T_sup [K]``, ``p_amb [Pa]``, ``T_amb [K]`` (absent ones stay nominal, eq. 81).
- TOML: ``[[segment]]`` tables with ``t`` and the inputs that change there (the others keep
  their previous value; the first segment starts from zero duties and nominal disturbances),
  and optionally top-level ``t_end`` (s) and ``initial`` (a named initial state).
"""

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from epc_hil.errors import ConfigError
from epc_hil.files import read_text, read_toml
from epc_hil.plant.profile import Profile
from epc_hil.plant.state import (
    D_NOMINAL, DIST_NAMES, DIST_UNITS, INPUT_NAMES, N_INPUTS, N_SIGNALS, N_STATES,
)
from epc_hil.solver.base import Stepper
from epc_hil.trace import Trace

MAX_ROWS = 1_000_000  # a trace row holds 36 numbers: 0.3 GB at most

_INPUT_COLUMNS = {**{name: ("1", k) for k, name in enumerate(INPUT_NAMES)},
                  **{name: (unit, N_INPUTS + k) for k, (name, unit) in enumerate(zip(DIST_NAMES, DIST_UNITS))}}


def simulate(stepper: Stepper, profile: Profile, t_end: float, dt_out: float) -> Trace:
    """Run ``stepper`` from its current time to ``t_end``, recording every ``dt_out`` seconds.

    Each ``advance`` ends at an output instant or at a switch of the profile, so the inputs
    are constant over every call.
    """
    t0 = stepper.t
    if not 0.0 < dt_out < math.inf:
        raise ConfigError(f"simulate: dt_out must be a positive finite time, got {dt_out}")
    if not t0 < t_end < math.inf:
        raise ConfigError(f"simulate: t_end = {t_end} must be a finite time after the start time {t0}")
    n = int(math.ceil((t_end - t0) / dt_out - 1e-9))
    if n > MAX_ROWS:
        raise ConfigError(f"simulate: {t_end - t0:g} s every {dt_out:g} s is {n} output rows, more than "
                          f"{MAX_ROWS}: choose a longer output interval (--dt-out)")
    times = np.minimum(t0 + dt_out * np.arange(n + 1), t_end)
    x = np.empty((n + 1, N_STATES))
    s = np.empty((n + 1, N_SIGNALS))
    x[0], s[0] = stepper.x, stepper.signals(*profile.at(t0))
    t_now = t0  # kept on the grid: the stepper's own sum of dt may drift by rounding
    for j in range(1, n + 1):
        for t_stop in (*profile.switches(t_now, times[j]), times[j]):
            stepper.advance(*profile.at(t_now), t_stop - t_now)
            t_now = t_stop
        x[j], s[j] = stepper.x, stepper.signals(*profile.at(t_now))
    return Trace(times, x, s)


@dataclasses.dataclass(frozen=True)
class ProfileFile:
    profile: Profile
    t_end: float | None = None
    initial: str | None = None


def read_profile(path) -> ProfileFile:
    """A profile from a ``.csv`` or ``.toml`` file (layouts in the module docstring)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return ProfileFile(_profile_csv(path, read_text(path, "profile")))
    if path.suffix.lower() == ".toml":
        return _profile_toml(path, read_toml(path, "profile"))
    raise ConfigError(f"{path}: a profile is a .csv or .toml file")


def _profile_csv(path: Path, text: str) -> Profile:
    rows = [row for row in csv.reader(text.splitlines()) if row and not row[0].startswith("#")]
    if not rows:
        raise ConfigError(f"{path}: empty profile")
    columns = [_column(path, c.strip()) for c in rows[0]]
    twice = sorted({c for c in columns if columns.count(c) > 1})
    if twice:
        raise ConfigError(f"{path}: column {twice[0]!r} is given twice")
    if columns[0] != "t" or not set(INPUT_NAMES) <= set(columns):
        raise ConfigError(f"{path}: header needs 't [s]' first and all of {', '.join(INPUT_NAMES)}")
    segments = []
    for n, row in enumerate(rows[1:], start=1):
        if len(row) != len(columns):
            raise ConfigError(f"{path}: row {n}: {len(row)} values for {len(columns)} columns")
        try:
            values = [float(v) for v in row]
        except ValueError:
            raise ConfigError(f"{path}: row {n}: not all numbers: {row!r}") from None
        ud = np.concatenate([np.zeros(N_INPUTS), D_NOMINAL])
        for name, value in zip(columns[1:], values[1:]):
            ud[_INPUT_COLUMNS[name][1]] = value
        segments.append((values[0], ud))
    return _segments(path, segments, "row")


def _column(path: Path, header: str) -> str:
    name, _, unit = header.partition(" [")
    unit = unit.rstrip("]") if unit else None
    if name == "t":
        if unit != "s":
            raise ConfigError(f"{path}: column 't' must be in [s]")
        return name
    if name not in _INPUT_COLUMNS:
        raise ConfigError(f"{path}: unknown column {header!r}")
    want = _INPUT_COLUMNS[name][0]
    if unit not in (want, None if want == "1" else want):
        raise ConfigError(f"{path}: column {name!r} must be in [{want}], got [{unit}]")
    return name


def _profile_toml(path: Path, data: dict) -> ProfileFile:
    unknown = data.keys() - {"segment", "t_end", "initial"}
    if unknown:
        raise ConfigError(f"{path}: unknown key(s): {', '.join(sorted(unknown))}")
    segments = []
    ud = np.concatenate([np.zeros(N_INPUTS), D_NOMINAL])
    raw = data.get("segment", [])
    if not isinstance(raw, list):
        raise ConfigError(f"{path}: segment must be an array of tables ([[segment]])")
    for n, seg in enumerate(raw, start=1):
        where = f"{path}: segment {n}"
        if not isinstance(seg, dict) or "t" not in seg:
            raise ConfigError(f"{where}: needs a start time t")
        ud = ud.copy()
        for key, value in seg.items():
            if key != "t" and key not in _INPUT_COLUMNS:
                raise ConfigError(f"{where}: unknown input {key!r}")
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{where}: {key} must be a number")
            if key != "t":
                ud[_INPUT_COLUMNS[key][1]] = value
        segments.append((float(seg["t"]), ud))
    t_end = data.get("t_end")
    if t_end is not None and (isinstance(t_end, bool) or not isinstance(t_end, (int, float))
                              or not math.isfinite(t_end) or t_end <= 0):
        raise ConfigError(f"{path}: t_end must be a positive number of seconds, not {t_end!r}")
    initial = data.get("initial")
    if initial is not None and not isinstance(initial, str):
        raise ConfigError(f"{path}: initial must name an initial state")
    return ProfileFile(_segments(path, segments, "segment"), None if t_end is None else float(t_end), initial)


def _segments(path: Path, segments, what: str) -> Profile:
    if not segments:
        raise ConfigError(f"{path}: the profile has no {what}s")
    for n, (t, ud) in enumerate(segments, start=1):
        try:
            Profile(np.array([t]), ud[None, :N_INPUTS], ud[None, N_INPUTS:])
        except ConfigError as exc:
            raise ConfigError(f"{path}: {what} {n}: {str(exc).split(': ', 1)[1]}") from None
        if n > 1 and not t > segments[n - 2][0]:
            raise ConfigError(f"{path}: {what} {n}: t = {t} must be after the previous {what}'s")
    t, ud = zip(*segments)
    ud = np.array(ud)
    return Profile(np.array(t), ud[:, :N_INPUTS], ud[:, N_INPUTS:])
