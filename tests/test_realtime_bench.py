import json

import numpy as np
import pytest

from epc_hil.cli import main
from epc_hil.solver.bench import random_duties, realtime_factor, step_cost


def test_random_duties_hold_each_command_and_switch_valves_off_about_half_the_time():
    u = random_duties(np.random.default_rng(0), 200_000, 1e-3)
    assert u.min() == 0.0 and u.max() <= 1.0
    assert 0.4 < np.mean(u == 0.0) < 0.6
    on = u[u > 0.0]
    assert on.min() >= 0.2
    switches = np.count_nonzero(np.diff(u, axis=0)) / (4 * 200.0)  # per valve and second
    assert 10.0 < switches < 30.0  # holds of 50 ms on average


def test_the_speed_figures_are_rates_over_the_run_and_order_statistics_of_the_calls():
    rtf = realtime_factor(2.0)
    assert rtf["sim_seconds"] == pytest.approx(2.0) and rtf["rtf_cpu"] > 0.0 and rtf["rtf_wall"] > 0.0
    for worst in (False, True):
        cost = step_cost(10_000, worst=worst)
        assert cost["calls"] == 10_000
        assert 0.0 < cost["median_us"] <= cost["p99_us"] <= cost["max_us"]


@pytest.mark.slow
def test_bench_json_merges_every_section_asked_for_into_one_object(capsys):
    assert main(["bench", "--json", "--plant", "--seconds", "1", "--calls", "10000", "--soak", "5"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) == {"plant", "soak"}
    assert set(result["plant"]) == {"realtime_factor", "advance_1ms", "advance_1ms_all_switching", "startup"}
    assert set(result["plant"]["startup"]) == {"cold", "warm"}
    assert result["soak"]["sim_seconds"] == pytest.approx(5.0)
