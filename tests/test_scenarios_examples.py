"""Every example scenario, run as a user runs it: against the reference ECU on the in-process
bus where it has an [ecu] program, else with its scripted commands."""

import dataclasses

import pytest

from epc_hil.plant.params import load_params
from epc_hil.scenarios.faults import FAULTS, GROUPS
from epc_hil.scenarios.format import load_scenario
from epc_hil.scenarios.report import summary_lines
from epc_hil.scenarios.runner import EXAMPLES, run_scenario

FILES = sorted(EXAMPLES.glob("*.toml"))
PARAMS = load_params()


def run(scenario):
    return run_scenario(scenario, PARAMS)


def test_at_least_twelve_examples_cover_every_fault_group_and_both_ways_of_running():
    scenarios = [load_scenario(f) for f in FILES]
    assert len(scenarios) >= 12
    assert {g for s in scenarios for g in s.groups} == set(GROUPS)
    assert any(s.ecu for s in scenarios) and any(s.commands for s in scenarios)
    assert all(s.expectations for s in scenarios)


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_example_scenario_passes(path):
    outcome = run(load_scenario(path))
    assert outcome.passed, "\n".join(summary_lines(outcome))
    assert len(outcome.records) >= len([e for e in outcome.scenario.events if e.at is not None])


@pytest.mark.parametrize("name", ["pressure-sensor-fails", "chamber-frames-lost", "chamber-crc-corrupt",
                                  "chamber-counter-frozen"])
def test_with_a_harmless_fault_instead_the_ecu_moves_on_and_the_scenario_fails(name):
    """The verdicts are not vacuous: the same run with a fault that changes nothing fails."""
    scenario = load_scenario(EXAMPLES / f"{name}.toml")
    fault = scenario.events[0]
    harmless = dataclasses.replace(fault, kind=FAULTS["sensor.offset"], params={"signal": "p_ch", "offset": 0.0})
    outcome = run(dataclasses.replace(scenario, events=(harmless,)))
    failed = {v.name for v in outcome.verdicts if not v.passed}
    assert "the ECU no longer moves the clutch: the piston stays near 12 mm" in failed


TOLERATED = {"bus-disturbed-tolerated"}  # its point: faults the ECU must ride through


@pytest.mark.parametrize("path", [f for f in FILES if f.stem not in TOLERATED], ids=lambda f: f.stem)
def test_without_its_faults_an_example_fails(path):
    """Each example's expectations see its faults: the same run without them fails."""
    scenario = load_scenario(path)
    assert not run(dataclasses.replace(scenario, events=())).passed
