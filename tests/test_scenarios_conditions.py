import numpy as np
import pytest

from epc_hil.plant.state import N_SIGNALS, N_STATES, P_CH, SIGNAL_NAMES, X_PST
from epc_hil.scenarios.conditions import ConditionError, compile_condition
from epc_hil.scenarios.variables import Sample, resolve


def sample(x_pst=0.0, p_ch=1e5, md=(0.0, 0.0, 0.0, 0.0), sensed_p_ch=None, t=0.0):
    x = np.zeros(N_STATES)
    x[X_PST], x[P_CH] = x_pst, p_ch
    signals = np.zeros(N_SIGNALS)
    signals[SIGNAL_NAMES.index("p_ch")] = p_ch
    sensed = signals.copy()
    if sensed_p_ch is not None:
        sensed[SIGNAL_NAMES.index("p_ch")] = sensed_p_ch
    return Sample(t, x, np.array(md, float), np.zeros(5), signals, sensed)


def cond(text):
    return compile_condition(text, resolve)


def test_comparison_reads_the_named_state():
    c = cond("x_pst > 0.010")
    assert not c.holds(sample(x_pst=0.009))
    assert c.holds(sample(x_pst=0.011))
    assert c.names == ("x_pst",)


def test_strict_and_non_strict_comparisons_differ_at_equality():
    assert not cond("x_pst > 0.01").holds(sample(x_pst=0.01))
    assert cond("x_pst >= 0.01").holds(sample(x_pst=0.01))
    assert cond("md_sl == 0 and md_bl == 0").holds(sample())
    assert not cond("md_sl == 0").holds(sample(md=(0.2, 0, 0, 0)))


def test_and_binds_tighter_than_or_and_not_negates():
    c = cond("x_pst > 0.02 or p_ch < 2e5 and not x_pst < 0.005")
    assert c.holds(sample(x_pst=0.03, p_ch=5e5))
    assert c.holds(sample(x_pst=0.01, p_ch=1.5e5))
    assert not c.holds(sample(x_pst=0.001, p_ch=1.5e5))
    assert not cond("(x_pst > 0.02 or p_ch < 2e5) and x_pst > 0.015").holds(sample(x_pst=0.01, p_ch=1e5))


def test_margin_is_the_distance_to_flipping():
    assert cond("x_pst < 0.021").evaluate(sample(x_pst=0.020)) == (True, pytest.approx(0.001))
    assert cond("x_pst < 0.021 and p_ch > 0").evaluate(sample(x_pst=0.020, p_ch=3e5)) == (True, pytest.approx(0.001))
    assert cond("not x_pst < 0.021").evaluate(sample(x_pst=0.020)) == (False, pytest.approx(-0.001))
    assert cond("x_pst > 0.021 or p_ch > 2e5").evaluate(sample(x_pst=0.020, p_ch=1e5)) == (False, pytest.approx(-0.001))


def test_arithmetic_and_abs_in_terms():
    c = cond("abs(sensed.p_ch - p_ch) > 0.5e5")
    assert not c.holds(sample(p_ch=3e5, sensed_p_ch=3.2e5))
    assert c.holds(sample(p_ch=3e5, sensed_p_ch=2.2e5))
    assert cond("(md_sl + md_bl) * 2 <= 1").holds(sample(md=(0.25, 0.25, 0, 0)))
    assert cond("-x_pst < -0.01").holds(sample(x_pst=0.02))


def test_division_by_zero_reads_as_infinite_instead_of_stopping_a_run():
    assert cond("p_ch / md_sl > 1e9").holds(sample())


def test_time_and_sensed_signals_are_variables():
    assert cond("t >= 0.5").holds(sample(t=0.5))
    assert cond("sensed.p_ch < 1").holds(sample(p_ch=4e5, sensed_p_ch=0.0))


@pytest.mark.parametrize("text, message", [
    ("x_pst > 0.010 and p_chamber < 2e5", "undefined variable 'p_chamber'"),
    ("x_pst >", "ends too early"),
    ("x_pst", "expected a comparison"),
    ("0.001 < x_pst < 0.02", "chained comparisons"),
    ("x_pst > 1 ; p_ch", "unexpected character ';'"),
    ("(x_pst > 1", "expected ')'"),
    ("x_pst > 1 p_ch", "unexpected 'p_ch'"),
    ("", "non-empty"),
])
def test_malformed_condition_is_an_error_saying_what_is_wrong(text, message):
    with pytest.raises(ConditionError, match=message.replace("(", r"\(").replace(")", r"\)")):
        cond(text)


def test_python_code_in_a_condition_is_not_executed():
    with pytest.raises(ConditionError):
        cond("__import__('os').system('false') == 0")
    with pytest.raises(ConditionError, match="undefined variable"):
        cond("__class__ > 0")
