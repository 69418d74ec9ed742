"""The release-bearing load of a diaphragm-spring clutch, from its springs (Fig. 3, Sec. 2, A19).

The paper names the parts that make the load "a highly non-linear function of the
displacement" (Sec. 7.3) but gives only a picture; ``model/clutch.toml`` gives the parts
instead, and this module turns them into the table ``x_pst -> F_load`` that the plant
interpolates. The mechanism (push type, Fig. 1):

- the **diaphragm spring**'s conical ring between the fulcrum ring (diameter ``D_i``) and
  the pressure plate (``D_e``) is a disc spring; its force at cone deflection ``s`` is the
  Almen-László relation (as in EN 16983, DIN 2092)
  ``F_d = 4 E / (1 - nu^2) t^4 / (K1 D_e^2) (s/t) ((h0/t - s/t)(h0/t - s/(2t)) + 1)``
  with ``K1 = ((delta - 1)/delta)^2 / (pi ((delta + 1)/(delta - 1) - 2/ln delta))``,
  ``delta = D_e / D_i``. With ``h0/t`` near 2 it is degressive: a maximum, then a falling branch;
- its **fingers** are levers about the fulcrum: the bearing at ``D_b`` moves ``i`` times the
  pressure plate's lift ``z`` and carries ``1/i`` of the plate force, ``i = (D_i - D_b) /
  (D_e - D_i)``; the fingers also bend, ``c_finger`` at the bearing;
- the friction disc's **cushion spring**, compressed while the clutch is engaged, carries the
  clamp load and gives it back over its travel ``delta_cushion`` (progressive, exponent
  ``n_cushion``);
- the **leaf springs** push the pressure plate back against the diaphragm spring, linearly.

Force balance on the plate, quasi-static (the moving masses are lumped into the piston, A16):
``i F_b = F_d(s0 + z) - F_cushion(z) - F_leaf(z)``; bearing travel ``x_b = i z + F_b /
c_finger``. The piston's zero is the engaged rest (eq. 80), where the bearing carries
``F_preload``: more than the holder spring, so the engaged piston rests on its stop.
"""

import math
from pathlib import Path

import numpy as np

from epc_hil.errors import ConfigError
from epc_hil.files import read_unit_table

# Every entry of the file: unit, and whether it must be > 0 ("pos") or >= 0 ("nonneg").
SCHEMA = {
    "E": ("Pa", "pos"), "nu": ("1", "nonneg"), "t": ("m", "pos"), "h0": ("m", "pos"),
    "s0": ("m", "nonneg"), "D_e": ("m", "pos"), "D_i": ("m", "pos"), "D_b": ("m", "pos"),
    "c_finger": ("N/m", "pos"), "delta_cushion": ("m", "pos"), "n_cushion": ("1", "pos"),
    "F_leaf0": ("N", "nonneg"), "c_leaf": ("N/m", "nonneg"), "F_preload": ("N", "pos"),
    "x_span": ("m", "pos"), "x_step": ("m", "pos"),
}
_Z_SAMPLES = 20001  # plate lifts the characteristic is computed at before it is tabulated


def read_clutch(path) -> dict:
    """The clutch's spring parameters from a TOML file of ``[key] value, unit, source`` entries."""
    path = Path(path)
    data = read_unit_table(path, "clutch parameters", {key: unit for key, (unit, _) in SCHEMA.items()})
    values = {}
    for key, entry in data.items():
        where = f"{path}: [{key}]"
        sign = SCHEMA[key][1]
        value = entry["value"]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{where}: value must be a finite number, got {value!r}")
        if value < 0 or (value == 0 and sign == "pos"):
            raise ConfigError(f"{where}: value must be {'> 0' if sign == 'pos' else '>= 0'}, got {value}")
        values[key] = float(value)
    missing = sorted(SCHEMA.keys() - values.keys())
    if missing:
        raise ConfigError(f"{path}: missing parameter(s): {', '.join(missing)}")
    return values


def almen_laszlo(s, E, nu, t, h0, D_e, D_i):
    """Disc-spring force at deflection ``s`` (m), loaded at D_e and supported at D_i (N)."""
    delta = D_e / D_i
    K1 = ((delta - 1.0) / delta) ** 2 / (math.pi * ((delta + 1.0) / (delta - 1.0) - 2.0 / math.log(delta)))
    return (4.0 * E / (1.0 - nu * nu) * t ** 4 / (K1 * D_e * D_e)
            * (s / t) * ((h0 / t - s / t) * (h0 / t - s / (2.0 * t)) + 1.0))


def lever_ratio(c: dict) -> float:
    """Bearing travel per pressure-plate lift: (D_i - D_b) / (D_e - D_i)."""
    return (c["D_i"] - c["D_b"]) / (c["D_e"] - c["D_i"])


def components(c: dict, z: np.ndarray) -> dict:
    """At pressure-plate lifts ``z``: the bearing travel ``x`` (from the engaged rest) and load
    ``F``, and each spring's share of it as seen at the bearing (``F = d - cushion - leaf``)."""
    i = lever_ratio(c)

    def spring(s):
        return almen_laszlo(s, c["E"], c["nu"], c["t"], c["h0"], c["D_e"], c["D_i"])

    F_leaf = c["F_leaf0"] - c["c_leaf"] * z
    F_clamp = spring(c["s0"]) - c["F_leaf0"] - i * c["F_preload"]  # carried by the cushion at rest
    F_cushion = F_clamp * np.clip(1.0 - z / c["delta_cushion"], 0.0, None) ** c["n_cushion"]
    F_d = spring(c["s0"] + z)
    F = (F_d - F_cushion - F_leaf) / i
    x = i * z + (F - c["F_preload"]) / c["c_finger"]
    return {"x": x, "F": F, "diaphragm": F_d / i, "cushion": F_cushion / i, "leaf": F_leaf / i,
            "F_clamp": F_clamp, "i": i}


def characteristic(c: dict, origin: str) -> tuple[np.ndarray, np.ndarray]:
    """The table (x_pst in m, F_load in N) on a grid of ``x_step`` from 0 to ``x_span``.

    Refused, naming ``origin`` and the point, if the springs give no clamp load at rest, a
    negative load, or a load that is not a function of the bearing travel (fingers so soft
    that the travel turns back on the falling branch).
    """
    if not c["D_e"] > c["D_i"] > c["D_b"]:
        raise ConfigError(f"{origin}: diameters must fall outwards in: D_e > D_i > D_b")
    if not c["nu"] < 0.5:
        raise ConfigError(f"{origin}: nu must be below 0.5, got {c['nu']}")
    i = lever_ratio(c)
    z = np.linspace(0.0, 2.0 * c["x_span"] / i, _Z_SAMPLES)
    parts = components(c, z)
    x, F = parts["x"], parts["F"]
    if not parts["F_clamp"] > 0.0:
        raise ConfigError(f"{origin}: the cushion spring carries no clamp load at rest "
                          f"({parts['F_clamp']:.0f} N): the preload or the leaf springs exceed the diaphragm spring")
    reach = np.flatnonzero(x > c["x_span"])
    end = reach[0] + 1 if reach.size else z.size
    back = np.flatnonzero(np.diff(x[:end]) <= 0.0)
    if back.size:
        j = back[0]
        raise ConfigError(f"{origin}: the load is not a function of x_pst: the bearing travel turns back at "
                          f"x_pst = {x[j] * 1e3:.3f} mm (F_load = {F[j]:.0f} N); stiffer fingers (c_finger) keep it going")
    if not reach.size:
        raise ConfigError(f"{origin}: the springs do not reach x_span = {c['x_span'] * 1e3:g} mm of bearing travel")
    grid = np.arange(0.0, c["x_span"] + 0.5 * c["x_step"], c["x_step"])
    table = np.interp(grid, x[:end], F[:end])
    return grid, table
