"""Bad input is a one-line error naming the file, key or option, before anything runs.

Each case is run through the command line as a user starts it: the exit status is 1 (2 for
an option argparse refuses) and standard error is one line, never a traceback.
"""

import pytest

from epc_hil.cli import main
from epc_hil.codec.database import DEFAULT_DBC, DEFAULT_MAPPING
from epc_hil.paths import MODEL_DIR, SCENARIOS_DIR

SCENARIO = SCENARIOS_DIR / "pressure-sensor-fails.toml"
NOT_UTF8 = "name = 'caf\xe9'\n".encode("latin-1")


def one_line_error(capsys, argv, *words, rc=1):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses an option value
        code = exc.code
    err = capsys.readouterr().err
    assert code == rc, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("epc-hil ") and "error:" in last, err
    if rc == 1:
        assert len(err.strip().splitlines()) == 1, err
    for word in words:
        assert word in last, last
    return last


def write(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path


# Each file kind, and the command that reads it first.
READERS = {
    "parameter file": lambda path: ["scenarios", "check", str(SCENARIO), "--params", str(path)],
    "mapping file": lambda path: ["scenarios", "check", str(SCENARIO), "--mapping", str(path)],
    "scenario file": lambda path: ["scenarios", "check", str(path)],
    "ECU program": lambda path: ["ecu", "-i", "virtual", "-c", "no-bus", "--program", str(path)],
    "profile": lambda path: ["simulate", "--profile", str(path)],
}


@pytest.mark.parametrize("what", READERS)
@pytest.mark.parametrize("content, says", [
    (NOT_UTF8, "not UTF-8"),
    ("x = [1, 2", "not valid TOML"),
    ("x = " + "[" * 50 + "]" * 50, "nested"),
    ("x = " + "[" * 100_000 + "]" * 100_000, "nested"),
])
def test_a_broken_toml_file_is_one_line_naming_it(tmp_path, capsys, what, content, says):
    path = write(tmp_path, "bad.toml", content)
    one_line_error(capsys, READERS[what](path), str(path), says)


@pytest.mark.parametrize("what", READERS)
def test_a_directory_given_as_a_file_is_one_line(tmp_path, capsys, what):
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    one_line_error(capsys, READERS[what](folder), str(folder), "directory")


@pytest.mark.parametrize("name, argv", [
    ("load.csv", lambda p: ["simulate", "disengage-sl", "--load-curve", str(p)]),
    ("profile.csv", lambda p: ["simulate", "--profile", str(p)]),
])
def test_a_csv_that_is_not_utf8_is_one_line(tmp_path, capsys, name, argv):
    one_line_error(capsys, argv(write(tmp_path, name, NOT_UTF8)), name, "not UTF-8")


def test_a_byte_order_mark_does_not_break_a_csv_header(tmp_path, capsys):
    curve = (MODEL_DIR / "load_curve.csv").read_text()
    path = write(tmp_path, "load.csv", "\ufeff" + curve)
    profile = write(tmp_path, "p.csv", "\ufefft [s],md_sl,md_bl,md_se,md_be\n0,0,0,0,0\n0.01,1,0,0,0\n")
    assert main(["simulate", "--profile", str(profile), "--t-end", "0.02", "--load-curve", str(path)]) == 0


@pytest.mark.parametrize("content, says", [
    ("t [s],md_sl,md_bl,md_se,md_be,md_sl\n0,0,0,0,0,0\n", "'md_sl' is given twice"),
    ("[[segment]]\nt = 0\nmd_sl = nan\n", "md_sl"),
])
def test_profile_values_are_checked(tmp_path, capsys, content, says):
    path = write(tmp_path, "p.csv" if content.startswith("t") else "p.toml", content)
    one_line_error(capsys, ["simulate", "--profile", str(path)], says)


def test_a_profile_segment_that_is_not_a_table_is_one_line(tmp_path, capsys):
    path = write(tmp_path, "p.toml", "segment = 5\n")
    one_line_error(capsys, ["simulate", "--profile", str(path)], str(path), "array of tables")


@pytest.mark.parametrize("old, new, says", [
    ("data_id = 0xFF20 }", "data_id = 0xFF20, profle = 1 }", "'profle'"),
    ("command_timeout = 0.050", "command_timeout = 50", "command_timeout"),
    ("command_timeout = 0.050", "command_timeout = 1e-4", "command_timeout"),
])
def test_mapping_keys_are_known_and_the_timeout_bounded(tmp_path, capsys, old, new, says):
    text = DEFAULT_MAPPING.read_text()
    assert old in text
    path = write(tmp_path, "m.toml", text.replace(old, new, 1))
    one_line_error(capsys, READERS["mapping file"](path), str(path), says)


def test_a_negative_cycle_time_is_refused(tmp_path, capsys):
    text = DEFAULT_DBC.read_text()
    old = 'BA_ "GenMsgCycleTime" BO_ 2365530252 5;'
    assert old in text
    dbc = write(tmp_path, "neg.dbc", text.replace(old, old.replace(" 5;", " -5;")))
    one_line_error(capsys, ["scenarios", "check", str(SCENARIO), "--dbc", str(dbc)], "GenMsgCycleTime -5 ms")


def scenario_with(tmp_path, **top):
    lines = ['name = "t"', 'description = "d"'] + [f"{k} = {v}" for k, v in top.items()]
    return write(tmp_path, "s.toml", "\n".join(lines) + "\n")


@pytest.mark.parametrize("top, says", [
    ({"duration": "1e12"}, "duration"),
    ({"duration": "1.0", "period": "1e-9"}, "period"),
    ({"duration": "1.0", "period": "1e299"}, "period"),
    ({"duration": "inf"}, "duration"),
])
def test_scenario_durations_and_periods_are_bounded(tmp_path, capsys, top, says):
    one_line_error(capsys, ["scenarios", "check", str(scenario_with(tmp_path, **top))], says)


def test_scenario_sizes_are_bounded(tmp_path, capsys):
    events = "".join(f"[[events]]\nat = 0.1\napply = 'sensor.offset'\nsignal = 'p_ch'\noffset = {k}\n"
                     for k in range(1001))
    path = write(tmp_path, "s.toml", 'name = "t"\ndescription = "d"\nduration = 1.0\n' + events)
    one_line_error(capsys, ["scenarios", "check", str(path)], "events", "1001 entries")


def test_a_condition_too_long_or_too_deep_is_refused_at_check(tmp_path, capsys):
    for condition, says in ((" and ".join(["x_pst > 0"] * 3000), "longer than"),
                            ("(" * 100 + "x_pst > 0" + ")" * 100, "nested")):
        path = write(tmp_path, "s.toml", 'name = "t"\ndescription = "d"\nduration = 0.1\n'
                     f'[[expect]]\nnever = "{condition}"\n')
        one_line_error(capsys, ["scenarios", "check", str(path)], "expect[0].never", says)


@pytest.mark.parametrize("argv, says", [
    (["run", "-i", "virtual", "--period", "1ns"], "--period"),
    (["run", "-i", "virtual", "--period", "1e6s"], "--period"),
    (["run", "-i", "virtual", "--period", "1e299s"], "--period"),
    (["run", "-i", "virtual", "--period", "inf"], "--period"),
    (["run", "-i", "virtual", "--duration", "nan"], "--duration"),
    (["run", "-i", "virtual", "--trace-rate", "inf"], "--trace-rate"),
    (["run", "-i", "virtual", "--trace-rate", "0"], "--trace-rate"),
    (["scenarios", "run", "--trace-rate", "0"], "--trace-rate"),
    (["simulate", "--profile", "p.csv", "--dt-out", "0"], "--dt-out"),
    (["simulate", "--profile", "p.csv", "--t-end", "inf"], "--t-end"),
    (["ecu", "-i", "virtual", "--setpoint", "nan"], "--setpoint"),
    (["ecu", "-i", "virtual", "--setpoint", "inf"], "--setpoint"),
    (["ecu", "-i", "virtual", "--shifts", "100000000"], "--shifts"),
    (["ecu", "-i", "virtual", "--shifts", "0"], "--shifts"),
])
def test_option_values_out_of_range_are_refused_by_the_parser(capsys, argv, says):
    one_line_error(capsys, argv, says, rc=2)


def test_simulate_refuses_more_output_rows_than_it_can_hold(capsys):
    one_line_error(capsys, ["simulate", "disengage-sl", "--dt-out", "1e-12"], "--dt-out", "output rows")


def test_run_reports_without_a_scenario_are_refused(capsys, tmp_path):
    one_line_error(capsys, ["run", "-i", "virtual", "--json", str(tmp_path / "v.json")], "--json", "--scenario")


def test_ecu_without_a_bus_says_how_to_configure_one(monkeypatch, tmp_path, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    one_line_error(capsys, ["ecu", "--setpoint", "5"], "no CAN bus configured")


def test_a_bus_keyword_the_interface_does_not_name_is_said(capsys):
    assert main(["run", "-i", "virtual", "-c", "kwargs", "--clock", "virtual", "--duration", "5ms",
                 "--bus-kwargs", "rx_queue_sise=5"]) == 0
    assert "--bus-kwargs rx_queue_sise: the virtual interface names no such parameter" in capsys.readouterr().err


def test_run_takes_a_partial_parameter_file_a_load_curve_and_single_values(tmp_path, capsys):
    partial = write(tmp_path, "mine.toml", '[mu_pst]\nvalue = 0.2\nunit = "1"\nsource = "measured"\n')
    curve = write(tmp_path, "curve.csv", (MODEL_DIR / "load_curve.csv").read_text())
    assert main(["run", "-i", "virtual", "-c", "own-clutch", "--clock", "virtual", "--duration", "10ms",
                 "--params", str(partial), "--load-curve", str(curve), "--set", "k_pst=90"]) == 0
    capsys.readouterr()
    one_line_error(capsys, ["run", "-i", "virtual", "--set", "mass=1"], "unknown parameter 'mass'")
