"""A scenario run's outcome: printed lines, a JSON report, and JUnit XML for CI systems."""

import json
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass

from epc_hil.files import write_file
from epc_hil.scenarios.engine import FaultRecord
from epc_hil.scenarios.format import Scenario
from epc_hil.scenarios.verdicts import Verdict


@dataclass
class Outcome:
    scenario: Scenario
    verdicts: list[Verdict]
    records: list[FaultRecord]
    t_end: float  # s of simulated time the run reached
    error: str | None = None  # why the run stopped early (the plant left its domain, say)

    @property
    def passed(self) -> bool:
        return self.error is None and all(v.passed for v in self.verdicts)


def _number(value: float):
    return value if math.isfinite(value) else str(value)


def _values(values: dict) -> str:
    return ", ".join(f"{k} = {v:.6g}" for k, v in values.items())


def verdict_line(v: Verdict) -> str:
    values = f" [{_values(v.values)}]" if v.values else ""
    return f"{'PASS' if v.passed else 'FAIL'}  {v.name}: {v.detail}{values}"


def summary_lines(outcome: Outcome) -> list[str]:
    lines = [verdict_line(v) for v in outcome.verdicts]
    if outcome.error:
        lines.append(f"ERROR the run stopped at {outcome.t_end:.4f} s: {outcome.error}")
    failed = sum(not v.passed for v in outcome.verdicts)
    lines.append(f"{outcome.scenario.name}: {len(outcome.verdicts) - failed} of {len(outcome.verdicts)} "
                 f"expectations passed, {len(outcome.records)} fault events, "
                 f"{'PASSED' if outcome.passed else 'FAILED'}")
    return lines


def to_json(outcome: Outcome) -> dict:
    s = outcome.scenario
    return {
        "scenario": s.name,
        "file": str(s.path),
        "passed": outcome.passed,
        "t_end": outcome.t_end,
        "error": outcome.error,
        "events": [{**asdict(r), "params": dict(r.params)} for r in outcome.records],
        "expectations": [verdict_json(v) for v in outcome.verdicts],
    }


def verdict_json(v: Verdict) -> dict:
    return {**asdict(v), "values": {k: _number(x) for k, x in v.values.items()},
            "margin": None if v.margin is None else _number(v.margin)}


def write_json(outcomes: list[Outcome], path) -> None:
    write_file(path, json.dumps([to_json(o) for o in outcomes], indent=2) + "\n", "--json")


def to_junit(outcomes: list[Outcome]) -> ET.ElementTree:
    """One test suite per scenario, one test case per expectation; a run that stopped early
    is an error case of its own."""
    root = ET.Element("testsuites", name="epc-hil scenarios")
    for o in outcomes:
        failures = sum(not v.passed for v in o.verdicts)
        suite = ET.SubElement(root, "testsuite", name=o.scenario.name, file=str(o.scenario.path),
                              tests=str(len(o.verdicts) + bool(o.error)), failures=str(failures),
                              errors=str(int(bool(o.error))))
        for v in o.verdicts:
            # No time attribute: JUnit's is the cost of a test, not the simulated instant that
            # decided it, which the verdict line gives.
            case = ET.SubElement(suite, "testcase", classname=f"scenarios.{o.scenario.name}", name=v.name)
            if not v.passed:
                failure = ET.SubElement(case, "failure", message=v.detail, type=v.kind)
                failure.text = f"{v.kind} {v.condition}\n{_values(v.values)}"
            ET.SubElement(case, "system-out").text = verdict_line(v)
        if o.error:
            case = ET.SubElement(suite, "testcase", classname=f"scenarios.{o.scenario.name}", name="run")
            ET.SubElement(case, "error", message=o.error)
        ET.SubElement(suite, "system-out").text = "\n".join(str(r) for r in o.records)
    for element in root.iter():
        element.text = _xml_text(element.text)
        element.attrib = {k: _xml_text(v) for k, v in element.attrib.items()}
    ET.indent(root)
    return ET.ElementTree(root)


# Characters XML 1.0 does not allow, even escaped: the C0 controls but tab, newline and return.
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


def _xml_text(text: str | None) -> str | None:
    """``text`` with the characters XML cannot hold written as ``\\xNN`` (a name from a file, say)."""
    if text is None:
        return None
    return _NOT_XML.sub(lambda m: f"\\x{ord(m.group()):02x}", text)


def write_junit(outcomes: list[Outcome], path) -> None:
    write_file(path, ET.tostring(to_junit(outcomes).getroot(), encoding="utf-8", xml_declaration=True), "--junit")
