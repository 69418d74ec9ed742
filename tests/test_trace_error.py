import math

import numpy as np
import pytest

from epc_hil.errors import ConfigError
from epc_hil.plant.state import N_SIGNALS, N_STATES, OUTPUT_NAMES, OUTPUT_STATES, SIGNAL_NAMES
from epc_hil.trace import HEADER, Trace, error_measure, total

T = np.linspace(0.0, 2.0, 20001)


def _trace(outputs: dict, t=T) -> Trace:
    """A trace whose outputs are the given functions of time (the rest zero)."""
    x = np.zeros((len(t), N_STATES))
    s = np.zeros((len(t), N_SIGNALS))
    for name, f in outputs.items():
        j = OUTPUT_NAMES.index(name)
        x[:, OUTPUT_STATES[j]] = s[:, j] = f(t)
    return Trace(t, x, s)


def test_constant_offset_gives_offset_over_mean():
    ref = _trace({"p_ch": lambda t: 4e5 + 0 * t})
    test = _trace({"p_ch": lambda t: 4e5 + 2e3 + 0 * t})
    assert error_measure(ref, test).e["p_ch"] == pytest.approx(2e3 / 4e5, rel=1e-12)


def test_sine_error_is_its_rms_over_the_mean():
    # (1/T) int (a sin(2 pi t))^2 dt = a^2 / 2 over whole periods; mean of 3 + sin is 3.
    ref = _trace({"x_pst": lambda t: 3.0 + np.sin(2 * np.pi * t)})
    test = _trace({"x_pst": lambda t: 3.0 + np.sin(2 * np.pi * t) + 0.3 * np.sin(4 * np.pi * t)})
    assert error_measure(ref, test).e["x_pst"] == pytest.approx(0.3 / math.sqrt(2) / 3.0, rel=1e-6)


def test_partial_error_is_the_euclidean_norm_of_the_outputs():
    ref = _trace({"p_ch": lambda t: 2e5 + 0 * t, "i_sl": lambda t: 2.0 + 0 * t})
    test = _trace({"p_ch": lambda t: 2.06e5 + 0 * t, "i_sl": lambda t: 2.08 + 0 * t})
    m = error_measure(ref, test)
    assert m.e["p_ch"] == pytest.approx(0.03) and m.e["i_sl"] == pytest.approx(0.04)
    assert m.partial == pytest.approx(0.05)


def test_spurious_signal_on_an_undriven_output_counts_against_its_range():
    ref = _trace({"p_ch": lambda t: 1e5 + 0 * t})
    test = _trace({"p_ch": lambda t: 1e5 + 0 * t, "i_be": lambda t: 0.4 + 0 * t})
    assert error_measure(ref, test).e["i_be"] == pytest.approx(0.4 / 4.0)


def test_test_trace_on_another_grid_is_interpolated():
    ref = _trace({"p_ch": lambda t: 1e5 + 1e5 * t})
    coarse = _trace({"p_ch": lambda t: 1e5 + 1e5 * t}, t=np.linspace(0.0, 2.0, 11))
    assert error_measure(ref, coarse).partial < 1e-12


def test_test_trace_must_cover_the_reference():
    with pytest.raises(ValueError, match="cover"):
        error_measure(_trace({}), _trace({}, t=np.linspace(0.0, 1.0, 11)))


def test_total_is_the_root_mean_square_of_the_partials():
    assert total([0.03, 0.04]) == pytest.approx(math.sqrt((0.03**2 + 0.04**2) / 2))


def test_csv_round_trip_keeps_every_value_and_carries_units(tmp_path):
    rng = np.random.default_rng(1)
    t = np.linspace(0, 0.01, 5)
    x = rng.normal(size=(5, N_STATES))
    s = rng.normal(size=(5, N_SIGNALS))
    for j, k in enumerate(OUTPUT_STATES):
        s[:, j] = x[:, k]
    path = tmp_path / "trace.csv"
    Trace(t, x, s).write_csv(path)
    header = path.read_text().splitlines()[0].split(",")
    assert header[0] == "t [s]" and "p_ch [Pa]" in header and "r_bl [kg/s]" in header
    back = Trace.read_csv(path)
    assert np.array_equal(back.t, t) and np.array_equal(back.x, x) and np.array_equal(back.s, s)
    assert set(SIGNAL_NAMES) <= {h.split(" [")[0] for h in header}


def test_csv_with_a_foreign_header_is_refused(tmp_path):
    path = tmp_path / "other.csv"
    path.write_text("time,p\n0,1\n")
    with pytest.raises(ConfigError, match=r"other\.csv: not a trace"):
        Trace.read_csv(path)


def test_csv_with_a_bad_row_names_it(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text(",".join(HEADER) + "\n" + ",".join(["0"] * len(HEADER)) + "\n"
                    + ",".join(["x"] * len(HEADER)) + "\n")
    with pytest.raises(ConfigError, match=r"bad\.csv: row 2"):
        Trace.read_csv(path)
