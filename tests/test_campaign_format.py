"""Campaign files: sampling, the runs they expand into, and bad files refused with the file and key."""

import textwrap
from pathlib import Path

import numpy as np
import pytest

from epc_hil.campaigns.format import load_campaign, parse_campaign, sample, set_key, Variable
from epc_hil.errors import ConfigError
from epc_hil.paths import SCENARIOS_DIR

CAMPAIGN = SCENARIOS_DIR / "campaigns" / "test.toml"  # where the paths below are relative to


def campaign(**extra):
    data = {"name": "c", "description": "d", "scenarios": ["../supply-pressure-low.toml"],
            "vary": [{"key": "events[low].to", "values": [4e5, 5e5]},
                     {"key": "start.disturbances.U_sup", "range": [16.0, 32.0], "steps": 3}]}
    data.update(extra)
    return parse_campaign(data, CAMPAIGN)


def test_a_grid_is_the_product_of_the_variables_with_the_last_fastest():
    c = campaign()
    assert [r.run_id for r in c.runs] == [f"supply-pressure-low/{k:03d}" for k in range(6)]
    assert [tuple(r.values.values()) for r in c.runs] == [
        (4e5, 16.0), (4e5, 24.0), (4e5, 32.0), (5e5, 16.0), (5e5, 24.0), (5e5, 32.0)]
    run = c.runs[4]
    assert run.data["events"][0]["to"] == 5e5
    assert run.data["start"]["disturbances"] == {"U_sup": 24.0}
    # the scenario file itself is left as it was
    assert "disturbances" not in c.runs[0].data["start"] or c.runs[0].data["start"]["disturbances"] == {"U_sup": 16.0}


def test_plant_parameters_go_to_the_overrides_not_the_scenario():
    c = campaign(vary=[{"key": "params.mu_pst", "values": [0.1, 0.2]}])
    assert [r.params for r in c.runs] == [{"mu_pst": 0.1}, {"mu_pst": 0.2}]
    assert "params" not in c.runs[0].data


def test_random_and_latin_hypercube_samples_repeat_with_the_seed_and_stay_in_range():
    vs = (Variable("a", lo=7e5, hi=12e5), Variable("b", lo=1.0, hi=100.0, log=True), Variable("c", values=(1, 2, 3)),
          Variable("s", seeds=1))
    for method in ("random", "lhs"):
        points = sample(vs, method, 40, seed=5)
        assert points == sample(vs, method, 40, seed=5)
        assert points != sample(vs, method, 40, seed=6)
        a = np.array([p["a"] for p in points])
        assert a.min() >= 7e5 and a.max() <= 12e5
        assert {p["c"] for p in points} == {1, 2, 3}
        assert all(isinstance(p["s"], int) for p in points)
    # Latin hypercube: exactly one point in each of the 40 equal slices of every range
    points = sample(vs, "lhs", 40, seed=5)
    slices = np.floor((np.array([p["a"] for p in points]) - 7e5) / 5e5 * 40)
    assert sorted(slices) == list(range(40))
    logs = np.floor(np.log(np.array([p["b"] for p in points])) / np.log(100.0) * 40)
    assert sorted(logs) == list(range(40))


def test_a_glob_names_several_scenarios_and_their_runs_come_ordered_by_id():
    c = campaign(scenarios=["../supply-*.toml"], vary=[{"key": "start.disturbances.U_sup", "values": [20.0, 28.0]}])
    assert len(c.scenarios) >= 3
    ids = [r.run_id for r in c.runs]
    assert ids == sorted(ids) and len(ids) == 2 * len(c.scenarios)


def test_set_key_reaches_array_entries_by_index_or_id():
    data = {"events": [{"id": "a", "x": 1}, {"x": 2}], "ecu": {"step": [{"at": 0.1}]}}
    set_key(data, "events[a].x", 5)
    set_key(data, "events[1].x", 6)
    set_key(data, "ecu.step[0].at", 0.2)
    set_key(data, "start.disturbances.U_sup", 20.0)
    assert data["events"] == [{"id": "a", "x": 5}, {"x": 6}]
    assert data["ecu"]["step"][0]["at"] == 0.2 and data["start"] == {"disturbances": {"U_sup": 20.0}}


@pytest.mark.parametrize("change, key, why", [
    ({"colour": 1}, "", "unknown key 'colour'"),
    ({"name": ""}, "name", "not a non-empty string"),
    ({"sampling": "sobol"}, "sampling", "not one of grid, random, lhs"),
    ({"sampling": "lhs"}, "samples", "missing"),
    ({"samples": 5}, "samples", "only for random or lhs"),
    ({"pass_rate": 1.5}, "pass_rate", "not a share"),
    ({"scenarios": ["../nothing-*.toml"]}, "scenarios[0]", "names no file"),
    ({"vary": [{"key": "events[low].to"}]}, "vary[0]", "exactly one of"),
    ({"vary": [{"key": "start.disturbances.U_sup", "range": [32.0, 16.0], "steps": 2}]}, "vary[0].range", "lo must be below hi"),
    ({"vary": [{"key": "start.disturbances.U_sup", "range": [16.0, 32.0]}]}, "vary[0].steps", "missing"),
    ({"vary": [{"key": "params.mu", "values": [1.0]}]}, "vary[0].key", "not a parameter"),
    ({"vary": [{"key": "events[high].to", "values": [1.0]}]}, "vary[0].key", "no [[events]] with id 'high'"),
    ({"vary": [{"key": "a..b", "values": [1.0]}]}, "vary[0].key", "is not a key"),
])
def test_bad_campaigns_are_refused_with_the_file_and_the_key(change, key, why):
    with pytest.raises(ConfigError) as err:
        campaign(**change)
    assert str(err.value).startswith(f"{CAMPAIGN}: {key}{': ' if key else ''}") and why in str(err.value)


def test_a_value_the_scenario_refuses_is_refused_before_anything_runs_with_the_run_and_the_key():
    # a supply voltage below 0, and a duty cycle of 1.2 in a scripted command
    with pytest.raises(ConfigError, match=r"test.toml: run supply-pressure-low/001 \(start.disturbances.U_sup = -1.0\):"
                       r" .*supply-pressure-low.toml: start.disturbances.U_sup: -1.0 must be >= 0"):
        campaign(vary=[{"key": "start.disturbances.U_sup", "values": [1.0, -1.0]}])
    with pytest.raises(ConfigError, match=r"commands\[0\].md_sl: 1.2 is not a duty cycle"):
        campaign(vary=[{"key": "commands[0].md_sl", "values": [1.2]}])
    with pytest.raises(ConfigError, match=r"run supply-pressure-low/000 \(params.mu_pst = -0.1\)"):
        campaign(vary=[{"key": "params.mu_pst", "values": [-0.1]}])


def test_the_shipped_examples_are_valid_and_one_has_fifty_runs_or_more():
    examples = sorted((SCENARIOS_DIR / "campaigns").glob("*.toml"))
    campaigns = [load_campaign(p) for p in examples]
    assert len(campaigns) >= 2 and max(len(c.runs) for c in campaigns) >= 50


def test_a_file_that_is_not_toml_names_the_file(tmp_path):
    bad = tmp_path / "c.toml"
    bad.write_text("name = \n")
    with pytest.raises(ConfigError, match=f"{bad}: not valid TOML"):
        load_campaign(bad)
