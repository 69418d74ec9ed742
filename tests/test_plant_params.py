import numpy as np
import pytest

from epc_hil.errors import ConfigError
from epc_hil.plant import params as P
from epc_hil.paths import MODEL_DIR
from epc_hil.plant.params import DEFAULT_TABLE, load_params


@pytest.fixture(scope="module")
def params():
    return load_params()


def _table_without(tmp_path, key):
    """The default table with one entry removed."""
    out, skip = [], False
    for line in DEFAULT_TABLE.read_text().splitlines():
        if line.startswith("["):
            skip = line == f"[{key}]"
        if not skip:
            out.append(line)
    path = tmp_path / "table.toml"
    path.write_text("\n".join(out))
    return path


def test_table7_values_land_in_each_valves_block(params):
    p = params.p
    assert p[P.valve_index(0, P.N)] == 600 and p[P.valve_index(1, P.N)] == 910  # sl small, bl big
    assert p[P.valve_index(2, P.R)] == 11.3 and p[P.valve_index(3, P.R)] == 9.1  # se small, be big
    assert p[P.valve_index(3, P.D)] == 0.0035 and p[P.valve_index(0, P.D_ARM)] == 0.010
    assert p[P.A_PST] == 0.0227 and p[P.M_PST] == 9.3922 and p[P.MU_PST] == 0.1391


def test_every_entry_names_its_source(params):
    assert set(params.sources) == set(P.SCHEMA)
    assert all(s == "Table 7" or s.startswith(("Table 7", "chosen:")) for s in params.sources.values())


def test_fault_entries_start_healthy(params):
    for k in range(4):
        assert params.p[P.valve_index(k, P.STUCK)] == 0.0
        assert params.p[P.valve_index(k, P.PWS_MODE)] == P.PWS_NORMAL
        assert params.p[P.valve_index(k, P.ALPHA)] == 0.6
    assert params.p[P.A_LEAK] == 0.0 and params.p[P.LOAD_SCALE] == 1.0


def test_parameter_vector_is_read_only(params):
    with pytest.raises(ValueError):
        params.p[P.MU_PST] = 0.0


def test_load_curve_is_read_in_metres_and_newtons():
    linear = load_params(load_curve=MODEL_DIR / "load_curve.csv")
    assert linear.load_x[0] == 0.0 and linear.load_x[-1] == pytest.approx(0.022)
    assert np.all(np.diff(linear.load_x) > 0)
    assert linear.load_F[0] == 1500.0 and linear.load_F[-1] == 9300.0


def test_the_clutch_springs_are_tabulated_every_tenth_of_a_millimetre_and_are_the_default():
    params = load_params(load_curve=MODEL_DIR / "clutch.toml")
    assert params.load_origin.endswith("clutch.toml")
    assert np.array_equal(load_params().load_F, params.load_F)
    assert params.load_x[-1] == pytest.approx(0.025) and np.allclose(np.diff(params.load_x), 1e-4)
    assert np.all(np.isfinite(params.load_F)) and params.load_F.min() >= 0.0


def test_a_dict_overrides_single_values_only(params):
    changed = load_params(overrides={"mu_pst": 0.2})
    assert changed.p[P.MU_PST] == 0.2
    assert changed.sources["mu_pst"] == "override"
    assert np.array_equal(np.delete(changed.p, P.MU_PST), np.delete(params.p, P.MU_PST))


def test_a_second_file_overrides_with_its_own_sources(tmp_path):
    extra = tmp_path / "mine.toml"
    extra.write_text('[R_sx]\nvalue = 10.0\nunit = "Ohm"\nsource = "measured on our bench"\n')
    changed = load_params(overrides=extra)
    assert changed.p[P.valve_index(0, P.R)] == 10.0 and changed.p[P.valve_index(2, P.R)] == 10.0
    assert changed.sources["R_sx"] == "measured on our bench"


def test_replace_derives_dependent_entries(params):
    changed = params.replace(x_lim2_sx=0.0012)
    assert changed.p[P.valve_index(0, P.G0)] == pytest.approx(0.0012 + params.values["g_res"])


def test_missing_key_is_named_with_the_file(tmp_path):
    path = _table_without(tmp_path, "m_pst")
    with pytest.raises(ConfigError, match=r"table\.toml.*missing.*m_pst"):
        load_params(path)


def test_wrong_unit_is_named(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[d_sx]\nvalue = 1.5\nunit = "mm"\nsource = "x"\n')
    with pytest.raises(ConfigError, match=r"mine\.toml.*\[d_sx\].*unit must be 'm'"):
        load_params(overrides=path)


def test_negative_mass_is_rejected():
    with pytest.raises(ConfigError, match=r"m_bx must be > 0"):
        load_params(overrides={"m_bx": -0.016})


def test_unknown_key_is_rejected():
    with pytest.raises(ConfigError, match="unknown parameter 'mass_pst'"):
        load_params(overrides={"mass_pst": 9.0})


def test_full_stroke_below_seat_is_rejected():
    with pytest.raises(ConfigError, match="x_lim2_sx must exceed x_lim1_sx"):
        load_params(overrides={"x_lim1_sx": 0.002})


def test_non_monotone_load_curve_names_file_and_row(tmp_path):
    curve = tmp_path / "curve.csv"
    curve.write_text("x_pst [mm],F_load [N]\n0,1500\n5,3000\n4,3500\n")
    with pytest.raises(ConfigError, match=r"curve\.csv: data row 3 \(4 mm, 3500 N\): not a function of x_pst"):
        load_params(load_curve=curve)


@pytest.mark.parametrize("rows, says", [
    ("0,1500\n5,-20\n", r"data row 2 \(5 mm, -20 N\): the load must not be negative"),
    ("0,1500\n5,nan\n", r"data row 2 \(5 mm, nan N\): values must be finite"),
    ("0,1500\n5,3000\n5,3500\n", r"data row 3 \(5 mm, 3500 N\): not a function of x_pst"),
    ("0,500\n22,7256\n", r"F_load = 500 N at x_pst = 0 mm breaks rest state \(80\).*at least 600 N"),
    ("0,1500\n22,12000\n", r"F_load = 8864 N at x_pst = 15.43 mm breaks rest state \(82\).*within 6308-8203 N"),
])
def test_a_load_curve_without_physical_sense_or_that_breaks_a_rest_state_names_file_and_point(tmp_path, rows, says):
    curve = tmp_path / "curve.csv"
    curve.write_text("x_pst [mm],F_load [N]\n" + rows)
    with pytest.raises(ConfigError, match=r"curve\.csv: " + says):
        load_params(load_curve=curve)


def test_a_parameter_set_that_breaks_a_rest_state_is_refused():
    with pytest.raises(ConfigError, match=r"clutch\.toml: F_load = 7249 N at x_pst = 15.43 mm breaks rest state \(82\)"):
        load_params(overrides={"mu_pst": 0.0}, load_curve=MODEL_DIR / "clutch.toml")  # (82) is 7 N off


def _clutch_file(tmp_path, **changes):
    text = (MODEL_DIR / "clutch.toml").read_text()
    for key, value in changes.items():
        head = f"[{key}]\nvalue = "
        start = text.index(head) + len(head)
        text = text[:start] + repr(value) + text[text.index("\n", start):]
    path = tmp_path / "clutch.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("changes, says", [
    ({"h0": 0.014, "c_finger": 3.0e5, "x_span": 0.075}, r"the load is not a function of x_pst: the bearing travel turns back at x_pst = \d+\.\d+ mm"),
    ({"F_preload": 9000.0}, r"the cushion spring carries no clamp load at rest"),
    ({"D_b": 0.38}, r"diameters must fall outwards in: D_e > D_i > D_b"),
    ({"t": -0.001}, r"\[t\]: value must be > 0"),
])
def test_clutch_springs_without_physical_sense_are_refused_naming_the_file(tmp_path, changes, says):
    with pytest.raises(ConfigError, match=r"clutch\.toml: " + says):
        load_params(load_curve=_clutch_file(tmp_path, **changes))


def test_load_curve_with_wrong_header_is_rejected(tmp_path):
    curve = tmp_path / "curve.csv"
    curve.write_text("x_pst [m],F_load [N]\n0,1500\n0.005,3000\n")
    with pytest.raises(ConfigError, match=r"curve\.csv: header"):
        load_params(load_curve=curve)


def test_a_parameter_set_is_read_once_per_version_of_its_table_and_its_load_curve(tmp_path):
    table, curve = tmp_path / "table.toml", tmp_path / "curve.csv"
    table.write_text(DEFAULT_TABLE.read_text())
    curve.write_text((MODEL_DIR / "load_curve.csv").read_text())
    first = load_params(table, load_curve=curve)
    assert load_params(table, load_curve=curve) is first  # shared: Params is immutable
    old = f"[mu_pst]\nvalue = {first.values['mu_pst']}\n"
    assert old in table.read_text()
    table.write_text(table.read_text().replace(old, "[mu_pst]\nvalue = 0.12\n"))
    changed = load_params(table, load_curve=curve)
    assert changed.values["mu_pst"] == 0.12 and first.values["mu_pst"] != 0.12
    curve.write_text(curve.read_text() + "\n")  # the same rows, another version of the file
    assert load_params(table, load_curve=curve) is not changed
