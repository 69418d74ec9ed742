import json

import pytest

from epc_hil.cli import main
from epc_hil.j1939.node import HOLD_OFF
from epc_hil.scenarios.runner import EXAMPLES

SCRIPTED = '''
name = "hold"
description = "Nothing commanded: the engaged clutch rests."
duration = 0.05
[[events]]
id = "offset"
at = 0.01
apply = "sensor.offset"
signal = "x_pst"
offset = 0.002
[[expect]]
name = "the reading shows the offset"
after = "offset"
always = "sensed.x_pst > 0.0019"
[[expect]]
name = "the piston moved"
within = 0.04
eventually = "x_pst > 0.001"
'''


def test_list_shows_every_example_and_the_fault_library(capsys):
    assert main(["scenarios", "list"]) == 0
    out = capsys.readouterr().out
    assert all(f.stem in out for f in EXAMPLES.glob("*.toml"))
    assert main(["scenarios", "list", "--faults"]) == 0
    out = capsys.readouterr().out
    assert "pneumatic.chamber_leak: leak from the chamber to ambient" in out
    assert "diameter (required): orifice diameter [m], in (0, 0.02]" in out


def test_check_prints_the_timeline_of_a_valid_file(capsys):
    assert main(["scenarios", "check", str(EXAMPLES / "chamber-leak.toml")]) == 0
    out = capsys.readouterr().out
    assert "OK: chamber-leak" in out and "pneumatic.chamber_leak diameter=0.001" in out


def test_check_of_a_bad_file_fails_naming_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCRIPTED.replace('signal = "x_pst"', 'signal = "x_piston"'))
    assert main(["scenarios", "check", str(bad)]) == 1
    assert f"{bad}: events[0].signal: 'x_piston' is not one of" in capsys.readouterr().err


def test_a_bus_fault_on_a_message_the_emulator_does_not_send_fails_the_check(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCRIPTED.replace('apply = "sensor.offset"\nsignal = "x_pst"\noffset = 0.002',
                                    'apply = "bus.stop"\nmessage = "EPC_ValveCmd"'))
    assert main(["scenarios", "check", str(bad)]) == 1
    assert "events[0].message: 'EPC_ValveCmd' is not a message the emulator sends" in capsys.readouterr().err


def test_run_prints_verdicts_writes_reports_and_fails_when_an_expectation_fails(tmp_path, capsys):
    path = tmp_path / "hold.toml"
    path.write_text(SCRIPTED)
    report, junit = tmp_path / "r.json", tmp_path / "r.xml"
    assert main(["scenarios", "run", str(path), "--json", str(report), "--junit", str(junit)]) == 1
    out = capsys.readouterr().out
    assert "apply  offset (sensor.offset" in out
    assert "PASS  the reading shows the offset" in out
    assert "FAIL  the piston moved: still false at the deadline" in out
    (result,) = json.loads(report.read_text())
    assert [e["passed"] for e in result["expectations"]] == [True, False]
    assert 'failures="1"' in junit.read_text()


def test_simulate_runs_a_scenario_offline_with_a_plant_trace(tmp_path, capsys):
    path = tmp_path / "hold.toml"
    path.write_text(SCRIPTED)
    out, report = tmp_path / "trace.csv", tmp_path / "r.json"
    assert main(["simulate", "--scenario", str(path), "--solver", "realtime", "--out", str(out),
                 "--dt-out", "0.01", "--json", str(report)]) == 1
    assert "FAIL  the piston moved" in capsys.readouterr().out
    rows = out.read_text().splitlines()
    assert rows[0].startswith("t [s],i_sl [A]") and len(rows) == 1 + 6  # 0, 10, ..., 50 ms
    assert json.loads(report.read_text())[0]["passed"] is False


def test_simulate_takes_a_scenario_or_cases_not_both(tmp_path, capsys):
    path = tmp_path / "hold.toml"
    path.write_text(SCRIPTED)
    assert main(["simulate", "engage-se", "--scenario", str(path)]) == 1
    assert "not several" in capsys.readouterr().err


def test_a_live_run_marks_every_fault_event_in_the_frame_log(tmp_path, capsys, request):
    path = tmp_path / "hold.toml"
    path.write_text(SCRIPTED)
    log = tmp_path / "run.asc"
    main(["run", "-i", "virtual", "-c", request.node.name, "--clock", "virtual", "--scenario", str(path),
          "--log", str(log)])
    assert "apply  offset (sensor.offset" in capsys.readouterr().err
    markers = [line for line in log.read_text().splitlines() if "sensor.offset" in line]
    # on the log's clock, the scenario's 0.01 s come after the actuator's address-claim hold-off
    assert len(markers) == 1 and float(markers[0].split()[0]) == pytest.approx(HOLD_OFF + 0.01)
