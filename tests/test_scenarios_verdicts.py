import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from epc_hil.plant.state import N_SIGNALS, P_CH, X_PST
from epc_hil.scenarios.engine import FaultRecord
from epc_hil.scenarios.format import parse_scenario
from epc_hil.scenarios.report import Outcome, summary_lines, to_junit, write_json
from epc_hil.scenarios.verdicts import Monitor

DT = 1e-3


def expectation(**row):
    data = {"name": "t", "description": "test", "duration": 1.0, "expect": [row],
            "events": [{"id": "fail", "at": 0.5, "apply": "sensor.short_to_ground", "signal": "p_ch"}]}
    return parse_scenario(data, Path("t.toml")).expectations[0]


class Sample:
    def __init__(self, t, x_pst=0.0, md=(0.0, 0.0, 0.0, 0.0)):
        self.t, self.x, self.u = t, np.zeros(16), np.array(md, float)
        self.x[X_PST], self.x[P_CH] = x_pst, 1e5
        self.d, self.signals, self.sensed = np.zeros(5), np.zeros(N_SIGNALS), np.zeros(N_SIGNALS)


def watch(exp, samples, anchor=None, t_end=None):
    m = Monitor(exp, end=1.0)  # the scenarios of expectation() last 1 s
    for s in samples:
        m.feed(s, anchor)
    return m.finish(t_end if t_end is not None else samples[-1].t, anchor)


def travel(t_end=1.0, peak=0.020, at=0.6):
    """A piston that rises linearly to ``peak`` at ``at`` s and falls back."""
    ts = np.arange(0.0, t_end + DT / 2, DT)
    return [Sample(t, peak * (t / at if t <= at else max(0.0, 2 - t / at))) for t in ts]


def test_never_passes_with_its_closest_approach():
    v = watch(expectation(never="x_pst > 0.021"), travel(peak=0.020))
    assert v.passed
    assert v.t == pytest.approx(0.6)
    assert v.values == {"x_pst": pytest.approx(0.020)}
    assert "closest at 0.6000 s" in v.detail


def test_never_fails_at_the_first_sample_that_breaks_it():
    v = watch(expectation(never="x_pst > 0.021"), travel(peak=0.0245))
    assert not v.passed
    # 24.5 mm at 0.6 s passes 21 mm at 0.5143 s: the first sample after is 0.515 s.
    assert v.t == pytest.approx(0.515)
    assert v.values["x_pst"] == pytest.approx(0.0245 * 0.515 / 0.6)
    assert v.detail == "true at 0.5150 s"


def test_always_fails_where_the_condition_first_is_false():
    v = watch(expectation(always="x_pst < 0.010"), travel())
    assert not v.passed and v.t == pytest.approx(0.3, abs=DT)


def duties_off_after(t_off):
    return [Sample(t, md=(0.0 if t >= t_off else 0.7, 0.0, 0.0, 0.0)) for t in np.arange(0.0, 1.0 + DT / 2, DT)]


def test_eventually_within_its_deadline_after_the_anchor_event():
    exp = expectation(after="fail", within=0.1, eventually="md_sl == 0 and md_bl == 0")
    v = watch(exp, duties_off_after(0.55), anchor=0.5)
    assert v.passed
    assert v.t == pytest.approx(0.55) and v.values == {"md_sl": 0.0, "md_bl": 0.0}
    assert "0.0500 s after 'fail'" in v.detail


def test_eventually_too_late_fails_at_the_deadline_with_the_values_then():
    v = watch(expectation(after="fail", within=0.1, eventually="md_sl == 0"), duties_off_after(0.65), anchor=0.5)
    assert not v.passed
    assert v.t == pytest.approx(0.6) and v.values == {"md_sl": 0.7}
    assert "still false at the deadline" in v.detail


def test_eventually_with_hold_fails_when_it_turns_false_again():
    samples = [Sample(t, md=(0.0 if 0.55 <= t < 0.8 else 0.7, 0, 0, 0)) for t in np.arange(0.0, 1.0 + DT / 2, DT)]
    exp = expectation(after="fail", within=0.1, eventually="md_sl == 0", hold=True)
    v = watch(exp, samples, anchor=0.5)
    assert not v.passed and v.t == pytest.approx(0.8)
    assert watch(exp, duties_off_after(0.55), anchor=0.5).passed


def test_an_anchor_event_that_never_fired_fails_the_expectation():
    v = watch(expectation(after="fail", within=0.1, eventually="md_sl == 0"), duties_off_after(0.0), anchor=None)
    assert not v.passed and v.t is None and "never happened" in v.detail


def test_a_window_the_run_did_not_cover_fails():
    v = watch(expectation(never="x_pst > 0.03", **{"from": 0.5, "for": 0.4}), travel(t_end=0.7))
    assert not v.passed and "before the window closed" in v.detail
    v = watch(expectation(never="x_pst > 0.03", **{"from": 0.9}), travel(t_end=0.7))
    assert not v.passed and "before the window opened" in v.detail


def outcome(passed_first=True, error=None):
    s = parse_scenario({"name": "demo", "description": "d", "duration": 1.0,
                        "expect": [{"name": "stays", "never": "x_pst > 0.021"},
                                   {"name": "vents", "within": 0.1, "eventually": "md_se > 0"}]}, Path("demo.toml"))
    a = watch(s.expectations[0], travel(peak=0.020 if passed_first else 0.024))
    b = watch(s.expectations[1], duties_off_after(0.0))
    rec = FaultRecord(0.5, "apply", "fail", "sensor.short_to_ground", {"signal": "p_ch"}, "at 0.5 s")
    return Outcome(s, [a, b], [rec], 1.0, error)


def test_json_report_holds_every_verdict_and_event(tmp_path):
    write_json([outcome()], tmp_path / "r.json")
    (report,) = json.loads((tmp_path / "r.json").read_text())
    assert report["scenario"] == "demo" and report["passed"] is False
    assert [e["passed"] for e in report["expectations"]] == [True, False]
    assert report["expectations"][0]["values"] == {"x_pst": pytest.approx(0.020)}
    assert report["events"][0]["fault"] == "sensor.short_to_ground"


def test_junit_report_has_a_case_per_expectation_and_the_failures():
    root = to_junit([outcome(error="plant left its physical domain")]).getroot()
    suite = root.find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("3", "1", "1")
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == ["stays", "vents", "run"]
    assert cases[0].find("failure") is None
    assert cases[0].find("system-out").text.startswith("PASS  stays: held from")
    assert "still false" in cases[1].find("failure").get("message")
    assert "sensor.short_to_ground" in suite.find("system-out").text
    ET.fromstring(ET.tostring(root))  # well-formed


def test_summary_prints_pass_and_fail_with_values():
    lines = summary_lines(outcome())
    assert lines[0].startswith("PASS  stays: held from 0.0000 s to 1.0000 s")
    assert "x_pst = 0.02" in lines[0]
    assert lines[1].startswith("FAIL  vents")
    assert lines[-1].endswith("FAILED")


def test_a_run_stopped_early_fails_an_expectation_of_the_whole_run():
    v = watch(expectation(never="x_pst > 0.03"), travel(t_end=0.6))
    assert not v.passed and "the run ended (0.6000 s) before the window closed (1.0000 s)" in v.detail


def test_margins_say_how_far_each_verdict_was_from_the_other():
    # never: 21 mm - 20 mm at the closest sample; broken: its margin at the first violation
    assert watch(expectation(never="x_pst > 0.021"), travel(peak=0.020)).margin == pytest.approx(0.001)
    assert watch(expectation(never="x_pst > 0.021"), travel(peak=0.0245)).margin <= 0.0
    # eventually: the time left before the deadline; 10 mm is reached at 0.3 s
    v = watch(expectation(eventually="x_pst >= 0.010", within=0.5), travel())
    assert v.passed and v.margin == pytest.approx(0.2)
    # a missed deadline measures how late it came true, within the window
    v = watch(expectation(eventually="x_pst >= 0.010", within=0.1), travel())
    assert not v.passed and v.margin == pytest.approx(-0.2)
    v = watch(expectation(eventually="x_pst > 0.030", within=0.1), travel())
    assert not v.passed and v.margin is None
