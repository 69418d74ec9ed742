"""Property-based tests of the file readers, the mapping loader and the condition grammar.

Whatever a file holds, reading it either succeeds or raises a ``ConfigError`` naming the
file: never another exception (a ``KeyError``, a ``TypeError``, a ``RecursionError``), which the
command line would print as a traceback. Conditions that parse evaluate like the arithmetic
they spell, on any sample, with a bounded stack.
"""

import json
import math
import string

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from epc_hil.codec.database import DEFAULT_DBC, DEFAULT_MAPPING, load
from epc_hil.ecu.program import load_program
from epc_hil.errors import ConfigError
from epc_hil.files import read_toml
from epc_hil.plant.params import load_params, read_load_curve
from epc_hil.plant.state import N_SIGNALS, N_STATES, P_CH, X_PST
from epc_hil.scenarios.conditions import MAX_DEPTH, ConditionError, compile_condition
from epc_hil.scenarios.format import load_scenario
from epc_hil.scenarios.variables import Sample, resolve
from epc_hil.solver.simulate import read_profile

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
MAPPING_TEXT = DEFAULT_MAPPING.read_text()

# ---- a small TOML writer for generated documents ----------------------------------------

KEYS = st.sampled_from(["name", "description", "duration", "period", "at", "apply", "signal", "value",
                        "t", "md_sl", "step", "shift", "segment", "events", "expect", "never", "unit",
                        "source", "kappa", "mu_pst", "message", "x", "setpoint_mm", "start", "case"])
SCALARS = (st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True) | st.booleans()
           | st.text(max_size=20))
VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(KEYS, inner, max_size=4),
                      max_leaves=20)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string, \\uXXXX escapes included
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"


DOCUMENTS = st.dictionaries(KEYS, VALUES, max_size=8).map(
    lambda doc: "".join(f"{k} = {toml_value(v)}\n" for k, v in doc.items()))


def read_or_refuse(read, path):
    """``read(path)`` succeeds or raises a ConfigError that names ``path``."""
    try:
        read(path)
    except ConfigError as exc:
        assert str(path) in str(exc), exc


READERS = {
    "scenario": (".toml", load_scenario),
    "parameters": (".toml", lambda p: load_params(overrides=p)),
    "ECU program": (".toml", load_program),
    "profile": (".toml", read_profile),
    "mapping": (".toml", lambda p: load(DEFAULT_DBC, p)),
    "load curve": (".csv", read_load_curve),
    "CSV profile": (".csv", read_profile),
}


@pytest.mark.parametrize("reader", READERS)
@FAST
@given(data=st.binary(max_size=400))
def test_any_bytes_are_read_or_refused_in_one_error(tmp_path, reader, data):
    suffix, read = READERS[reader]
    path = tmp_path / f"f{suffix}"
    path.write_bytes(data)
    read_or_refuse(read, path)


@pytest.mark.parametrize("reader", [r for r in READERS if READERS[r][0] == ".toml"])
@FAST
@given(text=DOCUMENTS)
def test_any_toml_document_is_read_or_refused_in_one_error(tmp_path, reader, text):
    suffix, read = READERS[reader]
    path = tmp_path / f"f{suffix}"
    path.write_text(text)
    read_or_refuse(read, path)


CSV_CELLS = st.sampled_from(["t [s]", "md_sl", "md_bl", "md_se", "md_be", "U_sup [V]", "x_pst [mm]", "F_load [N]",
                             "0", "1", "-1", "0.5", "nan", "inf", "1e308", "", "x", "\ufeff", "2", "10"])
CSV_TEXT = st.lists(st.lists(CSV_CELLS, min_size=1, max_size=7), min_size=1, max_size=6).map(
    lambda rows: "\n".join(",".join(r) for r in rows) + "\n")


@pytest.mark.parametrize("reader", ["load curve", "CSV profile"])
@FAST
@given(text=CSV_TEXT)
def test_any_csv_is_read_or_refused_in_one_error(tmp_path, reader, text):
    path = tmp_path / "f.csv"
    path.write_text(text)
    read_or_refuse(READERS[reader][1], path)


@FAST
@given(depth=st.integers(1, 5000), kind=st.sampled_from(["[", "{a = "]))
def test_nesting_of_any_depth_is_read_or_refused(tmp_path, depth, kind):
    close = "]" if kind == "[" else "}"
    path = tmp_path / "deep.toml"
    path.write_text("x = " + kind * depth + "1" + close * depth + "\n")
    read_or_refuse(lambda p: read_toml(p, "file"), path)


# ---- the mapping loader -----------------------------------------------------------------

def _tables(text: str) -> list[int]:
    """Line numbers after which a key may be added to a table or an inline table's line."""
    return [n for n, line in enumerate(text.splitlines()) if line.startswith("[") or " = {" in line]


MAPPING_LINES = MAPPING_TEXT.splitlines()


@FAST
@given(where=st.sampled_from(_tables(MAPPING_TEXT)), key=st.text(string.ascii_lowercase + "_", min_size=3, max_size=12))
def test_an_unknown_key_anywhere_in_the_mapping_is_refused_naming_it(tmp_path, where, key):
    lines = list(MAPPING_LINES)
    line = lines[where]
    assume(f"{key} =" not in MAPPING_TEXT and key not in ("quantum", "noise", "scale", "offset", "unit"))
    if " = {" in line:
        lines[where] = line.rstrip().removesuffix("}").rstrip() + f", {key} = 1 }}"
    else:
        lines.insert(where + 1, f"{key} = 1")
    path = tmp_path / "m.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError) as info:
        load(DEFAULT_DBC, path)
    assert str(path) in str(info.value) and key in str(info.value)


@FAST
@given(edits=st.lists(st.tuples(st.integers(0, len(MAPPING_LINES) - 1),
                                st.sampled_from(["delete", "duplicate", "value"]), SCALARS), min_size=1, max_size=3))
def test_a_mangled_mapping_is_loaded_or_refused_in_one_error(tmp_path, edits):
    lines = list(MAPPING_LINES)
    for n, what, value in edits:
        n %= len(lines)
        if what == "delete":
            del lines[n]
        elif what == "duplicate":
            lines.insert(n, lines[n])
        elif "=" in lines[n]:
            lines[n] = lines[n].split("=", 1)[0] + "= " + toml_value(value)
        if not lines:
            lines = ["x = 1"]
    path = tmp_path / "m.toml"
    path.write_text("\n".join(lines) + "\n")
    read_or_refuse(lambda p: load(DEFAULT_DBC, p), path)


# ---- the condition grammar --------------------------------------------------------------

@FAST
@given(text=st.text(alphabet=string.ascii_lowercase[:6] + "_.0123456789e ()<>=!+-*/" + "andortbs", max_size=300))
def test_any_text_compiles_or_is_refused_as_a_condition(text):
    try:
        condition = compile_condition(text, resolve)
    except ConditionError:
        return
    holds, margin = condition.evaluate(_sample(0.01, 2e5))
    assert isinstance(holds, bool) and isinstance(margin, float)


NAMES = {"x_pst": X_PST, "p_ch": P_CH}


def _sample(x_pst, p_ch):
    x = np.zeros(N_STATES)
    x[X_PST], x[P_CH] = x_pst, p_ch
    return Sample(0.0, x, np.zeros(4), np.zeros(5), np.zeros(N_SIGNALS), np.zeros(N_SIGNALS))


# Terms and conditions as (text, value(x_pst, p_ch)) pairs: the grammar must agree with Python.
TERMS = st.recursive(
    st.sampled_from([("x_pst", lambda x, p: x), ("p_ch", lambda x, p: p)])
    | st.integers(0, 1000).map(lambda n: (str(n), lambda x, p, n=n: float(n))),
    lambda inner: st.tuples(inner, st.sampled_from(["+", "-", "*"]), inner).map(
        lambda t: (f"({t[0][0]} {t[1]} {t[2][0]})",
                   lambda x, p, a=t[0][1], op=t[1], b=t[2][1]: {"+": a(x, p) + b(x, p), "-": a(x, p) - b(x, p),
                                                               "*": a(x, p) * b(x, p)}[op]))
    | inner.map(lambda a: (f"-{a[0]}", lambda x, p, f=a[1]: -f(x, p)))
    | inner.map(lambda a: (f"abs({a[0]})", lambda x, p, f=a[1]: abs(f(x, p)))),
    max_leaves=6)
COMPARISONS = st.tuples(TERMS, st.sampled_from(["<", "<=", ">", ">=", "==", "!="]), TERMS).map(
    lambda c: (f"{c[0][0]} {c[1]} {c[2][0]}",
               lambda x, p, a=c[0][1], op=c[1], b=c[2][1]: {"<": a(x, p) < b(x, p), "<=": a(x, p) <= b(x, p),
                                                           ">": a(x, p) > b(x, p), ">=": a(x, p) >= b(x, p),
                                                           "==": a(x, p) == b(x, p), "!=": a(x, p) != b(x, p)}[op]))
CONDITIONS = st.recursive(
    COMPARISONS,
    lambda inner: st.tuples(inner, st.sampled_from(["and", "or"]), inner).map(
        lambda t: (f"({t[0][0]} {t[1]} {t[2][0]})",
                   lambda x, p, a=t[0][1], op=t[1], b=t[2][1]: (a(x, p) and b(x, p)) if op == "and" else (a(x, p) or b(x, p))))
    | inner.map(lambda a: (f"not {a[0]}", lambda x, p, f=a[1]: not f(x, p))),
    max_leaves=8)


@FAST
@given(condition=CONDITIONS, x_pst=st.integers(0, 40), p_ch=st.integers(0, 20))
def test_a_condition_holds_exactly_when_the_arithmetic_it_spells_is_true(condition, x_pst, p_ch):
    text, expected = condition
    try:
        compiled = compile_condition(text, resolve)
    except ConditionError as exc:
        assert "nested" in str(exc)  # the generator may nest deeper than the grammar allows
        return
    x, p = x_pst * 1e-3, p_ch * 1e5
    assert compiled.holds(_sample(x, p)) == expected(x, p)


@FAST
@given(n=st.integers(1, 400), op=st.sampled_from(["and", "or"]))
def test_long_flat_chains_evaluate_without_a_deep_stack(n, op):
    text = f" {op} ".join(["x_pst > 0.001"] * n)
    assume(len(text) <= 4096)
    assert compile_condition(text, resolve).holds(_sample(0.01, 1e5))
    terms = " + ".join(["x_pst"] * n)
    if len(terms) + 4 <= 4096:
        assert compile_condition(terms + " > 0", resolve).holds(_sample(0.01, 1e5))


@given(depth=st.integers(0, 200))
@settings(max_examples=30, deadline=None)
def test_nesting_deeper_than_the_bound_is_refused(depth):
    text = "(" * depth + "x_pst > 0" + ")" * depth
    if depth <= MAX_DEPTH:
        assert compile_condition(text, resolve).holds(_sample(0.01, 1e5))
    else:
        with pytest.raises(ConditionError, match="nested"):
            compile_condition(text, resolve)
