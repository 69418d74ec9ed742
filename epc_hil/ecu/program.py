"""What the ECU is told to do: a timeline of position set-points and gear shifts.

From the command line (``--setpoint MM``, ``--shifts N``) or a small TOML program file::

    [shift]              # optional: the clutching cycle's positions (mm) and times (s)
    x_kiss_mm = 6.0

    [[step]]
    at = 0.2             # s after start; a step waits for the shift before it to finish
    setpoint_mm = 10.0   # hold the piston here

    [[step]]
    at = 1.0
    shift = true         # one full clutching cycle for a gear change
"""

import math
from dataclasses import dataclass, fields
from pathlib import Path

from epc_hil.ecu.shift import ShiftParams
from epc_hil.errors import ConfigError
from epc_hil.files import read_toml


MAX_STEPS = 100_000  # a day of gear shifts; --shifts has the same bound


@dataclass(frozen=True)
class Step:
    """At ``at`` s: hold ``x_set`` (m), or with ``x_set`` None run a gear shift."""

    at: float
    x_set: float | None = None

    @property
    def is_shift(self) -> bool:
        return self.x_set is None


def shifts(n: int, first: float = 0.2) -> list[Step]:
    """``n`` gear shifts, the first at ``first`` s, each next one as soon as the last has finished."""
    return [Step(first) for _ in range(n)]


_SHIFT_KEYS = {  # program key -> (ShiftParams field, factor to SI)
    "x_open_mm": ("x_open", 1e-3), "x_kiss_mm": ("x_kiss", 1e-3), "t_hold": ("t_hold", 1.0),
    "t_slow": ("t_slow", 1.0), "x_reached_mm": ("x_reached", 1e-3), "p_vented_bar": ("p_vented", 1e5),
}


def load_program(path: str | Path) -> tuple[list[Step], ShiftParams]:
    """Read a program file; every mistake is a ConfigError naming the file and key."""
    path = Path(path)
    return parse_program(path, read_toml(path, "ECU program"))


def parse_program(path: str | Path, doc: dict) -> tuple[list[Step], ShiftParams]:
    """A program already read from TOML (a scenario file's ``[ecu]`` table, say)."""
    path = Path(path)
    unknown = set(doc) - {"shift", "step"}
    if unknown:
        raise ConfigError(f"{path}: unknown key {sorted(unknown)[0]!r} (known: shift, step)")
    return _steps(path, doc.get("step", [])), _shift_params(path, doc.get("shift", {}))


def _number(path: Path, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{path}: {key} must be a finite number, got {value!r}")
    return float(value)


def _steps(path: Path, raw) -> list[Step]:
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{path}: step must be a non-empty array of tables ([[step]])")
    if len(raw) > MAX_STEPS:
        raise ConfigError(f"{path}: {len(raw)} steps, more than the {MAX_STEPS} a program may have")
    steps = []
    for k, entry in enumerate(raw):
        where = f"step[{k}]"
        if not isinstance(entry, dict) or "at" not in entry:
            raise ConfigError(f"{path}: {where}.at is missing")
        unknown = set(entry) - {"at", "setpoint_mm", "shift"}
        if unknown:
            raise ConfigError(f"{path}: {where}: unknown key {sorted(unknown)[0]!r}")
        at = _number(path, f"{where}.at", entry["at"])
        if at < 0 or (steps and at < steps[-1].at):
            raise ConfigError(f"{path}: {where}.at = {at} must be >= 0 and not before the step before")
        if ("setpoint_mm" in entry) == (entry.get("shift") is True):
            raise ConfigError(f"{path}: {where} needs exactly one of setpoint_mm or shift = true")
        if "setpoint_mm" in entry:
            x_set = _number(path, f"{where}.setpoint_mm", entry["setpoint_mm"]) * 1e-3
            if x_set < 0:
                raise ConfigError(f"{path}: {where}.setpoint_mm must be >= 0")
            steps.append(Step(at, x_set))
        else:
            steps.append(Step(at))
    return steps


def _shift_params(path: Path, raw) -> ShiftParams:
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: shift must be a table")
    values = {f.name: getattr(ShiftParams, f.name) for f in fields(ShiftParams)}
    for key, value in raw.items():
        if key not in _SHIFT_KEYS:
            raise ConfigError(f"{path}: shift.{key} is unknown (known: {', '.join(_SHIFT_KEYS)})")
        name, factor = _SHIFT_KEYS[key]
        values[name] = _number(path, f"shift.{key}", value) * factor
    try:
        return ShiftParams(**values)
    except ValueError as exc:
        raise ConfigError(f"{path}: shift: {exc}") from None
