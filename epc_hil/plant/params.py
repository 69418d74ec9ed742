"""The plant's parameters: Table 7 and the load curve from ``model/``, as one flat vector.

The load curve is the table of a clutch's springs (the default ``model/clutch.toml``,
``epc_hil.plant.clutch``) or a CSV table (``model/load_curve.csv``, or the user's own clutch's); either way it must be a function of x_pst, finite, never
negative, and keep the paper's two rest states (eqs. 80 and 82) at rest with the parameters.

Compiled code takes ``Params.p`` (float64) and indexes it through the constants below.
Global entries sit at fixed indices; each valve k (``VALVES`` order) owns a block of
``N_VALVE_P`` entries starting at ``valve_index(k, 0)``, so per-valve faults address one valve.

Entries that faults write at run time (defaults in brackets):

=================================  ===========================================================
``valve_index(k, STUCK)``          1: armature held at ``X_STUCK`` (jammed valve) [0]
``valve_index(k, X_STUCK)``        stroke where a stuck armature is held, m [0]
``valve_index(k, PWS_MODE)``       ``PWS_NORMAL`` / ``PWS_SHORTED`` (always fully on) /
                                   ``PWS_OPEN`` (no drive; the current decays through the
                                   avalanche clamp) [``PWS_NORMAL``]
``valve_index(k, R)``              coil resistance, Ohm (shorted turns lower it) [R_sx / R_bx]
``valve_index(k, K)``              armature damping, Ns/m (a slow valve) [k_smv]
``valve_index(k, ALPHA)``          flow coefficient (0 blocks the valve) [alpha]
``A_LEAK``                         effective leak area chamber -> ambient, m^2 [0]
``MU_PST``                         piston friction coefficient [mu_pst]
``LOAD_SCALE``                     factor on the load curve force [1]
=================================  ===========================================================
"""

import csv
import dataclasses
import math
import types
from pathlib import Path

import numpy as np

from epc_hil.errors import ConfigError
from epc_hil.files import kept_per_version, read_text, read_unit_table
from epc_hil.paths import MODEL_DIR
from epc_hil.plant import clutch
from epc_hil.plant.state import VALVES

DEFAULT_TABLE = MODEL_DIR / "table7.toml"
# The clutch's springs (model/clutch.toml) give the physical, degressive curve, the default;
# model/load_curve.csv is the earlier, nearly linear table (docs/plant.md, "The clutch characteristic").
CLUTCH_SPRINGS = MODEL_DIR / "clutch.toml"
DEFAULT_LOAD_CURVE = CLUTCH_SPRINGS
LINEAR_TABLE = MODEL_DIR / "load_curve.csv"

# Every file entry: unit, and whether the value must be > 0 ("pos") or >= 0 ("nonneg").
SCHEMA = {
    "kappa": ("1", "pos"), "mu0": ("Vs/Am", "pos"), "R_gas": ("J/kgK", "pos"),
    "r_DS": ("Ohm", "nonneg"), "U_BR": ("V", "pos"),
    "d_sx": ("m", "pos"), "d_bx": ("m", "pos"), "d_arm_sx": ("m", "pos"), "d_arm_bx": ("m", "pos"),
    "s_sx": ("N/m", "nonneg"), "s_bx": ("N/m", "nonneg"),
    "x0_sx": ("m", "nonneg"), "x0_bx": ("m", "nonneg"),
    "m_sx": ("kg", "pos"), "m_bx": ("kg", "pos"),
    "N_sx": ("1", "pos"), "N_bx": ("1", "pos"), "R_sx": ("Ohm", "pos"), "R_bx": ("Ohm", "pos"),
    "alpha": ("1", "nonneg"), "R_m": ("A/Vs", "nonneg"),
    "c_smv": ("N/m", "pos"), "k_smv": ("Ns/m", "nonneg"),
    "c_hsp": ("N/m", "nonneg"), "x_hsp0": ("m", "nonneg"),
    "A_pst": ("m2", "pos"), "V_d": ("m3", "pos"), "m_pst": ("kg", "pos"),
    "k_ht": ("W/m2K", "nonneg"), "A_ht": ("m2", "nonneg"),
    "mu_pst": ("1", "nonneg"), "k_pst": ("Ns/m", "nonneg"), "c_pst": ("N/m", "pos"),
    "x_lim1_sx": ("m", "nonneg"), "x_lim1_bx": ("m", "nonneg"),
    "x_lim2_sx": ("m", "pos"), "x_lim2_bx": ("m", "pos"), "g_res": ("m", "pos"),
    "zeta_stop": ("1", "nonneg"),
    "x_lim1_pst": ("m", "nonneg"), "x_lim2_pst": ("m", "pos"),
    "P_lin": ("1", "pos"), "v_stick": ("m/s", "pos"), "tau_stick": ("s", "pos"),
    "T_ch_min": ("K", "pos"), "T_ch_max": ("K", "pos"),
    "reverse_flow": ("1", "nonneg"),
}

# Global entries of p.
(KAPPA, MU0, R_GAS, R_DS, U_BR, R_M, C_SMV,
 A_PST, V_D, M_PST, MU_PST, K_PST, C_PST, K_STOP_PST, C_HSP, X_HSP0, X_LIM1_PST, X_LIM2_PST,
 K_HT, A_HT, P_LIN, V_STICK, TAU_STICK, A_LEAK, LOAD_SCALE, T_CH_MIN, T_CH_MAX,
 REVERSE_FLOW) = range(28)
VALVE_BASE = 28

# Fields of a valve's block.
(N, R, D, D_ARM, S, X0, M, K, ALPHA, X_LIM1, X_LIM2, G0, K_STOP,
 STUCK, X_STUCK, PWS_MODE) = range(16)
N_VALVE_P = 16
N_P = VALVE_BASE + len(VALVES) * N_VALVE_P

PWS_NORMAL, PWS_SHORTED, PWS_OPEN = 0.0, 1.0, 2.0

SIZE = {"sl": "sx", "bl": "bx", "se": "sx", "be": "bx"}  # the load and exhaust pairs share a size


def valve_index(k: int, field: int) -> int:
    """Index in p of ``field`` of valve ``k`` (``VALVES`` order)."""
    return VALVE_BASE + k * N_VALVE_P + field


@dataclasses.dataclass(frozen=True)
class Params:
    """A validated parameter set. ``p`` is read-only: a stepper copies it into its live vector."""

    values: types.MappingProxyType
    sources: types.MappingProxyType
    p: np.ndarray
    load_x: np.ndarray  # piston position, m, strictly increasing
    load_F: np.ndarray  # load force, N
    origin: str
    load_origin: str = ""  # the file the load curve came from

    def replace(self, **overrides: float) -> "Params":
        """A copy with single values changed (keys of ``model/table7.toml``)."""
        values = dict(self.values)
        sources = dict(self.sources)
        for key, value in overrides.items():
            values[key] = _check_value("overrides", key, value)
            sources[key] = "override"
        return _build(values, sources, self.load_x, self.load_F, self.origin, self.load_origin)


def load_params(path=None, overrides=None, load_curve=None) -> Params:
    """Read a parameter file (default ``model/table7.toml``) and apply ``overrides``.

    ``overrides`` is a dict ``{key: value}`` in the file's units, or the path of a second
    TOML file holding only the entries to change.
    """
    table = Path(path) if path is not None else DEFAULT_TABLE
    params = _read_params(table, load_curve or DEFAULT_LOAD_CURVE)
    if overrides is None:
        return params
    if isinstance(overrides, dict):
        return params.replace(**overrides)
    extra, extra_sources = _read_table(Path(overrides), complete=False)
    merged = params.replace(**extra)
    return dataclasses.replace(merged, sources=types.MappingProxyType({**merged.sources, **extra_sources}))


@kept_per_version(maxsize=8, files=2)
def _read_params(table: Path, curve) -> Params:
    """The parameter set of a table and a load curve, once per version of the two files: each
    emulator reads them (a closed-loop run twice, for the ECU's calibration), and reading the
    springs' curve costs a millisecond. ``Params`` is immutable."""
    values, sources = _read_table(table, complete=True)
    return _build(values, sources, *read_load_curve(curve), str(table), str(curve))


def read_load_curve(path) -> tuple[np.ndarray, np.ndarray]:
    """The load characteristic (x_pst in m, F_load in N) from a clutch's springs (``.toml``, as
    ``model/clutch.toml``) or a table: CSV ``x_pst [mm], F_load [N]``, ``#`` lines are comments."""
    path = Path(path)
    if path.suffix.lower() == ".toml":
        return clutch.characteristic(clutch.read_clutch(path), str(path))
    lines = [line for line in read_text(path, "load curve").splitlines() if line.strip() and not line.startswith("#")]
    rows = list(csv.reader(lines))
    if not rows or [c.strip() for c in rows[0]] != ["x_pst [mm]", "F_load [N]"]:
        raise ConfigError(f"{path}: header must be 'x_pst [mm],F_load [N]'")
    xs, fs = [], []
    for n, row in enumerate(rows[1:], start=2):
        try:
            x_mm, force = (float(c) for c in row)
        except ValueError:
            raise ConfigError(f"{path}: data row {n - 1}: expected two numbers, got {row!r}") from None
        point = f"data row {n - 1} ({x_mm:g} mm, {force:g} N)"
        if not (math.isfinite(x_mm) and math.isfinite(force)):
            raise ConfigError(f"{path}: {point}: values must be finite")
        if force < 0.0:
            raise ConfigError(f"{path}: {point}: the load must not be negative")
        if xs and x_mm * 1e-3 <= xs[-1]:
            raise ConfigError(f"{path}: {point}: not a function of x_pst: x_pst must increase strictly "
                              f"(the row before is at {xs[-1] * 1e3:g} mm)")
        xs.append(x_mm * 1e-3)
        fs.append(force)
    if len(xs) < 2:
        raise ConfigError(f"{path}: the load curve needs at least two rows")
    return np.array(xs), np.array(fs)


def _read_table(path: Path, complete: bool):
    data = read_unit_table(path, "parameter file", {key: spec[0] for key, spec in SCHEMA.items()})
    values, sources = {}, {}
    for key, entry in data.items():
        values[key] = _check_value(str(path), key, entry["value"])
        sources[key] = str(entry["source"])
    missing = sorted(SCHEMA.keys() - values.keys()) if complete else []
    if missing:
        raise ConfigError(f"{path}: missing parameter(s): {', '.join(missing)}")
    return values, sources


def _check_value(where: str, key: str, value) -> float:
    if key not in SCHEMA:
        raise ConfigError(f"{where}: unknown parameter {key!r}")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: {key} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{where}: {key} must be finite")
    if value < 0 or (value == 0 and SCHEMA[key][1] == "pos"):
        need = "> 0" if SCHEMA[key][1] == "pos" else ">= 0"
        raise ConfigError(f"{where}: {key} must be {need}, got {value}")
    return value


def _build(values: dict, sources: dict, load_x, load_F, origin: str, load_origin: str) -> Params:
    v = values
    _check_consistency(origin, v)
    _check_rest_states(origin, load_origin, v, load_x, load_F)
    p = np.zeros(N_P)
    for index, key in ((KAPPA, "kappa"), (MU0, "mu0"), (R_GAS, "R_gas"), (R_DS, "r_DS"),
                       (U_BR, "U_BR"), (R_M, "R_m"), (C_SMV, "c_smv"), (A_PST, "A_pst"),
                       (V_D, "V_d"), (M_PST, "m_pst"), (MU_PST, "mu_pst"), (K_PST, "k_pst"),
                       (C_PST, "c_pst"), (C_HSP, "c_hsp"), (X_HSP0, "x_hsp0"),
                       (X_LIM1_PST, "x_lim1_pst"), (X_LIM2_PST, "x_lim2_pst"), (K_HT, "k_ht"),
                       (A_HT, "A_ht"), (P_LIN, "P_lin"), (V_STICK, "v_stick"),
                       (TAU_STICK, "tau_stick"), (T_CH_MIN, "T_ch_min"), (T_CH_MAX, "T_ch_max"),
                       (REVERSE_FLOW, "reverse_flow")):
        p[index] = v[key]
    # Contact damping of a stop: zeta times the critical damping of the stop spring on the mass.
    p[K_STOP_PST] = 2.0 * v["zeta_stop"] * math.sqrt(v["c_pst"] * v["m_pst"])
    p[LOAD_SCALE] = 1.0
    for k, valve in enumerate(VALVES):
        sz = SIZE[valve]
        block = {N: v[f"N_{sz}"], R: v[f"R_{sz}"], D: v[f"d_{sz}"], D_ARM: v[f"d_arm_{sz}"],
                 S: v[f"s_{sz}"], X0: v[f"x0_{sz}"], M: v[f"m_{sz}"], K: v["k_smv"],
                 ALPHA: v["alpha"], X_LIM1: v[f"x_lim1_{sz}"], X_LIM2: v[f"x_lim2_{sz}"],
                 G0: v[f"x_lim2_{sz}"] + v["g_res"],
                 K_STOP: 2.0 * v["zeta_stop"] * math.sqrt(v["c_smv"] * v[f"m_{sz}"]),
                 PWS_MODE: PWS_NORMAL}
        for field, value in block.items():
            p[valve_index(k, field)] = value
    p.flags.writeable = False
    load_x = np.array(load_x, dtype=float)
    load_F = np.array(load_F, dtype=float)
    load_x.flags.writeable = load_F.flags.writeable = False
    return Params(types.MappingProxyType(dict(values)), types.MappingProxyType(dict(sources)),
                  p, load_x, load_F, origin, load_origin)


def _check_consistency(origin: str, v: dict) -> None:
    for sz in ("sx", "bx"):
        if v[f"x_lim2_{sz}"] <= v[f"x_lim1_{sz}"]:
            raise ConfigError(f"{origin}: x_lim2_{sz} must exceed x_lim1_{sz}")
    if v["x_lim2_pst"] <= v["x_lim1_pst"]:
        raise ConfigError(f"{origin}: x_lim2_pst must exceed x_lim1_pst")
    if not v["kappa"] > 1.0:
        raise ConfigError(f"{origin}: kappa must exceed 1, got {v['kappa']}")
    P_crit = (2.0 / (v["kappa"] + 1.0)) ** (v["kappa"] / (v["kappa"] - 1.0))
    if not P_crit < v["P_lin"] < 1.0:
        raise ConfigError(f"{origin}: P_lin must lie between P_crit = {P_crit:.4f} and 1, got {v['P_lin']}")
    if v["T_ch_max"] <= v["T_ch_min"]:
        raise ConfigError(f"{origin}: T_ch_max must exceed T_ch_min")
    if v["reverse_flow"] not in (0.0, 1.0):
        raise ConfigError(f"{origin}: reverse_flow must be 1 (on) or 0 (off: the paper's A6), got {v['reverse_flow']}")


def _check_rest_states(origin: str, load_origin: str, v: dict, load_x, load_F) -> None:
    """The paper's engaged (80) and disengaged (82) states must rest with no valve active.

    At rest the holder spring, the gauge pressure and the load must balance within the
    friction band mu (p_ch - p_amb) A_pst (Table 6) at ambient pressure p_amb = 1 bar; at (80)
    the piston rests on its stop x_lim1_pst, which can only push: so the load there must at
    least match the holder spring.
    """
    from epc_hil.plant.cases import INITIAL_STATES  # cases builds on profiles, not on params
    from epc_hil.plant.state import D_NOMINAL, P_AMB, P_CH, X_PST

    for eq, name in (("80", "engaged"), ("82", "disengaged")):
        x0 = INITIAL_STATES[name]
        x_pst, gauge = x0[X_PST], x0[P_CH] - D_NOMINAL[P_AMB]
        F_load = float(np.interp(x_pst, load_x, load_F))
        F_push = gauge * v["A_pst"] + v["c_hsp"] * (v["x_hsp0"] - x_pst)
        band = v["mu_pst"] * abs(gauge) * v["A_pst"]
        on_stop = x_pst <= v["x_lim1_pst"]
        if (F_push - F_load > band) or (not on_stop and F_load - F_push > band):
            need = (f"at least {F_push - band:.0f} N" if on_stop
                    else f"within {F_push - band:.0f}-{F_push + band:.0f} N")
            raise ConfigError(
                f"{load_origin}: F_load = {F_load:.0f} N at x_pst = {x_pst * 1e3:g} mm breaks rest state "
                f"({eq}) with {origin}: at {x0[P_CH] / 1e5:g} bar it must be {need} "
                f"(pressure and holder spring {F_push:.0f} N, friction band +-{band:.0f} N)")
