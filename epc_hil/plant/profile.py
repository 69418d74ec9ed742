"""Input profiles: duties ``u`` and disturbances ``d`` held piecewise constant over time."""

import dataclasses
import math

import numpy as np

from epc_hil.errors import ConfigError
from epc_hil.plant.state import DIST_NAMES, INPUT_NAMES, N_INPUTS, P_AMB, P_SUP, T_AMB, T_SUP, U_SUP

_POSITIVE = (P_SUP, T_SUP, P_AMB, T_AMB)  # a pressure or temperature of zero has no physical sense


def check_inputs(u, d, where: str) -> None:
    """Raise ``ConfigError`` naming the input if ``u`` or ``d`` makes no physical sense."""
    for name, value in zip(INPUT_NAMES, u):
        if not math.isfinite(value) or not 0.0 <= value <= 1.0:
            raise ConfigError(f"{where}: {name} = {value} is outside [0, 1]")
    for k, (name, value) in enumerate(zip(DIST_NAMES, d)):
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {name} = {value} is not a finite number")
        if (k in _POSITIVE and value <= 0.0) or (k == U_SUP and value < 0.0):
            need = "> 0" if k in _POSITIVE else ">= 0"
            raise ConfigError(f"{where}: {name} = {value} must be {need}")


@dataclasses.dataclass(frozen=True)
class Profile:
    """Segment j holds ``u[j]``, ``d[j]`` from ``t[j]`` until ``t[j + 1]`` (the last one for ever)."""

    t: np.ndarray  # (n,) s, strictly increasing
    u: np.ndarray  # (n, 4) duties
    d: np.ndarray  # (n, 5) disturbances

    def __post_init__(self):
        t, u, d = (np.array(a, dtype=float) for a in (self.t, self.u, self.d))
        if (t.ndim != 1 or len(t) == 0 or u.shape != (len(t), N_INPUTS)
                or d.shape != (len(t), len(DIST_NAMES))):
            raise ConfigError("profile: t, u and d must describe the same segments")
        for j in range(len(t)):
            if not math.isfinite(t[j]) or (j and t[j] <= t[j - 1]):
                raise ConfigError(f"profile segment {j + 1}: start time {t[j]} must increase strictly")
            check_inputs(u[j], d[j], f"profile segment {j + 1} (t = {t[j]:g} s)")
        for name, a in (("t", t), ("u", u), ("d", d)):
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    @classmethod
    def from_segments(cls, segments) -> "Profile":
        """From ``[(t_start, u, d), ...]``."""
        t, u, d = zip(*segments)
        return cls(np.array(t), np.array(u), np.array(d))

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The inputs in force at ``t`` (a switch at ``t`` already applies)."""
        j = max(int(np.searchsorted(self.t, t, side="right")) - 1, 0)
        return self.u[j], self.d[j]

    def switches(self, t_a: float, t_b: float) -> np.ndarray:
        """Switching instants strictly inside (t_a, t_b)."""
        return self.t[(self.t > t_a) & (self.t < t_b)]
