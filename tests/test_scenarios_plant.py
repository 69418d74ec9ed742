"""The model faults that no example shows, acting on the real plant."""

from pathlib import Path

import pytest

from epc_hil.plant.params import load_params
from epc_hil.scenarios.format import parse_scenario
from epc_hil.scenarios.runner import run_scenario

PARAMS = load_params()


def outcome(events, expect, commands, duration=0.15, case="engaged"):
    data = {"name": "t", "description": "d", "duration": duration, "start": {"case": case},
            "commands": commands, "events": events, "expect": expect}
    return run_scenario(parse_scenario(data, Path("t.toml")), PARAMS)


def verdicts(events, expect, commands, **kw):
    return [v.passed for v in outcome(events, expect, commands, **kw).verdicts]


def test_a_valve_stuck_open_passes_air_with_its_coil_off():
    expect = [{"from": 0.02, "always": "x_sl > 0.00099 and r_sl > 0 and i_sl == 0"},
              {"within": 0.15, "eventually": "p_ch > 1.5e5"}]
    assert verdicts([{"at": 0.0, "apply": "valve.stuck_open", "valve": "sl"}], expect, []) == [True, True]
    assert verdicts([], expect, []) == [False, False]


def test_a_valve_stuck_at_a_stroke_stays_there_when_driven():
    expect = [{"from": 0.02, "always": "abs(x_bl - 0.0003) < 1e-6 and i_bl > 2.0"}]
    commands = [{"at": 0.0, "md_bl": 1.0}]
    assert verdicts([{"at": 0.0, "apply": "valve.stuck_at", "valve": "bl", "stroke": 0.0003}], expect, commands) == [True]
    assert verdicts([], expect, commands) == [False]


def test_an_open_power_stage_drives_no_current():
    expect = [{"always": "i_se == 0 and x_se <= 0"}]
    commands = [{"at": 0.0, "md_se": 1.0}]
    run = dict(case="disengaged")
    assert verdicts([{"at": 0.0, "apply": "valve.power_stage", "valve": "se", "mode": "open"}], expect, commands, **run) == [True]
    assert verdicts([], expect, commands, **run) == [False]


@pytest.mark.parametrize("alpha_factor, passed", [(0.25, True), (1.0 - 1e-9, False)])
def test_a_clogged_valve_fills_the_chamber_slower(alpha_factor, passed):
    # Healthy, the big load valve alone passes 3 bar before 0.12 s (see valve-coil-open).
    expect = [{"never": "p_ch > 3e5"}]
    commands = [{"at": 0.0, "md_bl": 1.0}]
    events = [{"at": 0.0, "apply": "valve.clogged", "valve": "bl", "alpha_factor": alpha_factor}]
    assert verdicts(events, expect, commands) == [passed]


def test_a_plant_leaving_its_domain_ends_the_run_with_the_diagnosis():
    o = outcome([{"at": 0.0, "apply": "temperature.supply", "to": 3000.0}], [{"never": "x_pst > 0.03"}],
                [{"at": 0.0, "md_sl": 1.0, "md_bl": 1.0}], duration=0.3)
    assert "plant left its physical domain" in o.error and "T_ch" in o.error
    assert o.t_end < 0.3 and not o.passed
    assert "before the window closed" in o.verdicts[0].detail
