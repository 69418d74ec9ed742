"""Outputs are safe and reports stay valid: an earlier file survives a failed run, a write
error is one line naming the file with the bus closed, and a report is always well-formed."""

import errno
import json
import xml.dom.minidom
from pathlib import Path

import can
import pytest

from epc_hil.cli import main
from epc_hil.codec import PlantCodec, load
from epc_hil.errors import ConfigError, SimulationError
from epc_hil.runtime.bus import BusLink
from epc_hil.runtime.clock import VirtualClock
from epc_hil.runtime.log import FrameLog
from epc_hil.runtime.loop import PeriodLoop
from epc_hil.scenarios.format import parse_scenario
from epc_hil.scenarios.report import Outcome, to_junit, write_json, write_junit
from epc_hil.scenarios.runner import run_files, run_scenario
from test_reliability_inputs import one_line_error
from test_scenarios_engine import RampPlant

OLD = b"an earlier run's log\n"


class Ramp(RampPlant):
    """``RampPlant`` as a solver class: made of the parameters and the start state."""

    def __init__(self, params, x0):
        super().__init__()
        self.params = params
        self.reset(x0)


def left_in(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_a_start_that_fails_leaves_earlier_outputs_as_they_were(tmp_path, capsys):
    log, trace = tmp_path / "run.blf", tmp_path / "plant.csv"
    log.write_bytes(OLD)
    trace.write_bytes(OLD)
    one_line_error(capsys, ["run", "-i", "socketcan", "-c", "no-such-can9", "--log", str(log),
                            "--trace", str(trace)], "cannot open the CAN bus")
    assert log.read_bytes() == OLD and trace.read_bytes() == OLD
    assert left_in(tmp_path) == ["plant.csv", "run.blf"]  # no temporary file left either


@pytest.mark.parametrize("argv, says", [
    (["--trace", "{dbc}"], "--trace"),
    (["--log", "{out}/a.asc", "--trace", "{out}/a.asc"], "--trace"),
    (["--log", "{out}/missing/a.asc"], "no such directory"),
    (["--trace", "{out}"], "is a directory"),
    (["--log", "{out}/a.xyz"], "python-can writes no .xyz log"),
])
def test_outputs_that_clash_or_cannot_be_written_are_refused_before_the_bus_opens(tmp_path, capsys, argv, says):
    dbc = tmp_path / "copy.dbc"
    dbc.write_text((Path(__file__).parents[1] / "dbc" / "epc.dbc").read_text())
    before = dbc.read_bytes()
    argv = [a.format(dbc=dbc, out=tmp_path) for a in argv]
    # A bus that cannot be opened: a refused output must be refused before it is tried.
    one_line_error(capsys, ["run", "-i", "socketcan", "-c", "no-such-can9", "--dbc", str(dbc), *argv], says)
    assert dbc.read_bytes() == before


class _FullDisk:
    """A python-can writer on a full disk: every write fails."""

    def __init__(self, after: int):
        self.after = after

    def on_message_received(self, msg):
        self.after -= 1
        if self.after < 0:
            raise OSError(errno.ENOSPC, "No space left on device")

    def stop(self):
        raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.parametrize("after", [0, 50])
def test_a_full_disk_ends_the_run_in_one_error_naming_the_log_with_the_bus_closed(tmp_path, monkeypatch, after):
    path = tmp_path / "run.blf"
    path.write_bytes(OLD)
    monkeypatch.setattr(can, "Logger", lambda filename: _FullDisk(after))
    link = BusLink(lambda: can.Bus(interface="virtual", channel="full-disk"), lambda t, text: None)
    emulator = PeriodLoop(link, PlantCodec(load()), RampPlant(), VirtualClock(1e-3), frame_log=FrameLog(path))
    with pytest.raises(ConfigError, match=f"--log {path}: cannot write: No space left on device"):
        emulator.run(1.0)
    assert not link.up
    assert path.read_bytes() == OLD and left_in(tmp_path) == ["run.blf"]


def test_a_log_that_fails_only_when_closed_fails_the_run_visibly(tmp_path, monkeypatch):
    # BLF buffers its frames: a full disk may show only at the last flush.
    monkeypatch.setattr(can, "Logger", lambda filename: _FullDisk(10**9))
    link = BusLink(lambda: can.Bus(interface="virtual", channel="full-disk-close"), lambda t, text: None)
    emulator = PeriodLoop(link, PlantCodec(load()), RampPlant(), VirtualClock(1e-3),
                        frame_log=FrameLog(tmp_path / "run.blf"))
    with pytest.raises(ConfigError, match="cannot write"):
        emulator.run(0.05)
    assert not link.up and left_in(tmp_path) == []


def test_reports_into_a_missing_directory_are_one_line(tmp_path, capsys):
    one_line_error(capsys, ["scenarios", "run", str(Path(__file__).parents[1] / "scenarios" / "supply-pressure-loss.toml"),
                            "--json", str(tmp_path / "no" / "v.json")], "--json", "no such directory")


def scenario(tmp_path=Path("t.toml"), **extra):
    return parse_scenario({"name": "t", "description": "d", "duration": 0.05, **extra}, Path(tmp_path))


def test_control_characters_in_names_leave_the_junit_xml_well_formed(tmp_path):
    s = scenario(name="bell\x07 and nul\x00", expect=[{"name": "esc\x1b[31m", "always": "p_ch > 0"}])
    outcome = run_scenario(s, solver=Ramp)
    path = tmp_path / "v.xml"
    write_junit([outcome], path)
    doc = xml.dom.minidom.parse(str(path))  # expat: refuses what XML 1.0 does not allow
    names = [c.getAttribute("name") for c in doc.getElementsByTagName("testcase")]
    assert names == ["esc\\x1b[31m"]
    assert doc.getElementsByTagName("testsuite")[0].getAttribute("name") == "bell\\x07 and nul\\x00"


class _NaNPlant(Ramp):
    def signals(self, u, d):
        s = super().signals(u, d)
        if self.t > 0.02:
            s[:] = float("nan")
        return s


@pytest.mark.parametrize("kind", ["never", "always", "eventually"])
def test_a_condition_that_reads_nan_fails_its_expectation(kind):
    row = {kind: "u_term_sl > 1e9", "name": "x"} if kind == "never" else {kind: "u_term_sl < 1e9", "name": "x"}
    if kind == "eventually":
        row = {kind: "u_term_sl > 1e9", "within": 0.04, "name": "x"}
    verdict, = run_scenario(scenario(expect=[row]), solver=_NaNPlant).verdicts
    assert not verdict.passed
    if kind != "eventually":
        assert "NaN" in verdict.detail


def test_sensor_faults_that_compose_to_nan_end_the_run_with_verdicts(tmp_path):
    s = scenario(events=[{"id": "huge", "at": 0.01, "apply": "sensor.gain", "signal": "p_ch", "gain": 1e308},
                         {"id": "zero", "at": 0.02, "apply": "sensor.gain", "signal": "p_ch", "gain": 0.0}],
                 expect=[{"name": "held", "always": "p_ch > 0"}])
    outcome = run_scenario(s, solver=Ramp)
    assert outcome.error and "sensed p_ch = inf" in outcome.error and "huge" in outcome.error
    assert outcome.t_end == pytest.approx(0.01)
    verdict, = outcome.verdicts
    assert not verdict.passed and "before the window closed" in verdict.detail
    path = tmp_path / "v.json"
    write_json([outcome], path)
    assert json.loads(path.read_text())[0]["error"] == outcome.error


def test_sensor_faults_that_compose_to_nan_in_a_live_run_write_the_verdicts(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('name = "nan"\ndescription = "d"\nduration = 0.1\n'
                    '[[events]]\nat = 0.01\napply = "sensor.gain"\nsignal = "p_ch"\ngain = 1e308\n'
                    '[[events]]\nat = 0.02\napply = "sensor.gain"\nsignal = "p_ch"\ngain = 0.0\n'
                    '[[expect]]\nalways = "p_ch > 0"\n')
    report = tmp_path / "v.json"
    last = one_line_error_in_run(capsys, ["run", "-i", "virtual", "-c", "nan-live", "--clock", "virtual",
                                          "--scenario", str(path), "--json", str(report)])
    assert "sensed p_ch = inf" in last
    assert json.loads(report.read_text())[0]["passed"] is False


def one_line_error_in_run(capsys, argv):
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


class _FailingFirst(Ramp):
    """The first plant made fails at its first advance, the others ramp."""

    made = 0

    def __init__(self, params, x0):
        super().__init__(params, x0)
        type(self).made += 1
        self.fails = type(self).made == 1

    def advance(self, u, d, dt):
        if self.fails:
            raise SimulationError("reference integrator failed at t = 0.000000 s: step size too small")
        super().advance(u, d, dt)


def test_a_solver_failure_in_one_scenario_is_a_failed_scenario_in_the_report(tmp_path):
    folder = tmp_path / "s"
    folder.mkdir()
    for name in ("a", "b"):
        (folder / f"{name}.toml").write_text(f'name = "{name}"\ndescription = "d"\nduration = 0.02\n'
                                             '[[expect]]\nalways = "p_ch > 0"\n')
    outcomes = run_files([folder], solver=_FailingFirst, json_path=tmp_path / "v.json", echo=lambda line: None)
    assert [o.passed for o in outcomes] == [False, True]
    assert "integrator failed" in outcomes[0].error
    assert [r["passed"] for r in json.loads((tmp_path / "v.json").read_text())] == [False, True]


def test_a_duration_not_a_multiple_of_the_period_does_not_fail_the_last_window():
    s = scenario(duration=0.0505, expect=[{"name": "x", "always": "p_ch >= 0"}])
    outcome = run_scenario(s, solver=Ramp)
    assert outcome.passed, outcome.verdicts
    assert outcome.t_end >= 0.0505


def test_junit_of_a_run_error_is_well_formed():
    outcome = Outcome(scenario(), [], [], 0.0, "plant left \x01 its domain")
    xml.dom.minidom.parseString(json_free(to_junit([outcome])))


def json_free(tree) -> bytes:
    import xml.etree.ElementTree as ET

    return ET.tostring(tree.getroot(), encoding="utf-8")
