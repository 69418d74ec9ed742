"""Campaign runs: failing, crashing and killed runs in the report; the same JSON from any
executor and worker count, a Dask LocalCluster included; the single run a summary names
repeats from the command line."""

import dataclasses
import gc
import json
import os
import threading

import pytest

from epc_hil.campaigns import execute, report
from epc_hil.campaigns.format import load_campaign, parse_campaign
from epc_hil.cli import main
from epc_hil.paths import SCENARIOS_DIR

# The tests here share a Dask LocalCluster: with pytest-xdist (scripts/test) they run on one
# worker, which starts it once.
pytestmark = pytest.mark.xdist_group("campaign_run")

CAMPAIGN = SCENARIOS_DIR / "campaigns" / "test.toml"


@pytest.fixture(scope="module")
def campaign():
    """Scripted scenarios (fast); the low supply at 6 bar lets the chamber pass 5 bar: those runs fail."""
    return parse_campaign({
        "name": "small", "description": "d", "scenarios": ["../supply-pressure-low.toml", "../worn-clutch.toml"],
        "sampling": "lhs", "samples": 4, "seed": 2,
        "vary": [{"key": "start.disturbances.U_sup", "range": [16.0, 32.0]},
                 {"key": "start.disturbances.p_sup", "values": [9.5e5]}]}, CAMPAIGN)


@pytest.fixture(scope="module")
def failing():
    return parse_campaign({
        "name": "failing", "description": "d", "scenarios": ["../supply-pressure-low.toml"],
        "vary": [{"key": "events[low].to", "values": [5e5, 6e5]}]}, CAMPAIGN)


def pool_of(jobs):
    return execute.process_pool(jobs), lambda: execute.process_pool(jobs)


def run(c, jobs=2, **kw):
    out = execute.run_all(c.runs, *pool_of(jobs), in_flight=2 * jobs, **kw)
    return [out.results[k] for k in sorted(out.results)], out


def json_bytes(c, results, tmp_path, name):
    path = tmp_path / name
    report.write_json(c, results, len(results) == len(c.runs), path)
    return path.read_bytes()


def test_a_failing_run_is_a_failed_run_with_its_verdicts(failing):
    execute.warm()
    results, _ = run(failing)
    assert [r.status for r in results] == ["passed", "failed"]
    failed = results[1]
    # At 6 bar: not the 5 bar the scenario states, the chamber past 5.01 bar, and with more air
    # to give back it is still above 4 bar at the end of the supply's ramp down to 3 bar.
    assert [v["passed"] for v in failed.verdicts] == [False, False, True, True, False, True]
    assert failed.verdicts[1]["margin"] < 0  # the chamber went past 5.01 bar
    t = report.tally(results)["supply-pressure-low"]
    assert (t.passed, t.failed, t.errors) == (1, 1, 0) and not t.ok(1.0) and t.ok(0.5)
    assert t.expectations["the chamber never exceeds the supply"].worst.run_id == failed.run_id


def crash_on_second(run_one):
    def crashing(spec, **kw):
        if spec.run_id.endswith("/001"):
            raise RuntimeError("boom")
        return run_one(spec, **kw)
    return crashing


def die_on_second(run_one):
    def dying(spec, **kw):
        if spec.run_id.endswith("/001"):
            os._exit(3)
        return run_one(spec, **kw)
    return dying


@pytest.mark.parametrize("fault, why", [(crash_on_second, "the run raised RuntimeError: boom"),
                                        (die_on_second, "the worker process died during the run")])
def test_a_crashing_run_or_a_dying_worker_is_one_error_in_the_report_and_the_others_run(
        campaign, fault, why, tmp_path, monkeypatch):
    # The pool's workers are forked after the patch, so they run the faulty run_one.
    monkeypatch.setattr(execute, "run_one", fault(execute.run_one))
    results, _ = run(campaign)
    assert len(results) == len(campaign.runs) == 8
    errors = [r for r in results if r.status == "error"]
    assert [r.run_id for r in errors] == ["supply-pressure-low/001", "worn-clutch/001"]
    assert all(r.error == why for r in errors)
    assert all(r.verdicts for r in results if r.status != "error")
    lines = report.summary_lines(campaign, results, True)
    assert any(f"ERROR supply-pressure-low/001: {why}" in line for line in lines)
    assert lines[-1].endswith("FAILED")
    junit = (tmp_path / "j.xml")
    report.write_junit(campaign, results, junit)
    text = junit.read_text()
    assert text.count("<testcase ") == 8 and text.count("<error ") == 2


def test_an_interrupted_campaign_returns_the_runs_that_finished(campaign, tmp_path):
    seen = []

    def stop_after_three(result):
        seen.append(result)
        if len(seen) == 3:
            raise KeyboardInterrupt

    results, out = run(campaign, jobs=1, on_result=stop_after_three)
    assert out.interrupted and 3 <= len(results) < len(campaign.runs)
    data = json.loads(json_bytes(campaign, results, tmp_path, "partial.json"))
    assert data["complete"] is False and data["passed"] is False and len(data["runs"]) == len(results)


def test_a_campaign_that_ends_leaves_no_thread_of_its_pool_behind(failing):
    before = set(threading.enumerate())
    results, out = run(failing)
    assert len(results) == 2 and not out.interrupted
    assert set(threading.enumerate()) <= before


def test_a_pool_worker_keeps_what_it_inherited_out_of_the_collectors_view():
    # A full collection in a forked worker would otherwise walk (and write to) every object of
    # the parent, the compiled code's included: about 80 ms each time.
    with execute.process_pool(1) as pool:
        assert pool.submit(gc.get_freeze_count).result() > 10_000


def test_the_warm_up_leaves_a_runs_codecs_nothing_to_compile(monkeypatch):
    """Each message's packing and unpacking is compiled once per process: done in the parent
    before the fork, not by every worker in its first run."""
    from epc_hil.codec import frames
    from epc_hil.codec.ecu_side import EcuCodec
    from epc_hil.codec.plant_side import PlantCodec

    frames._packer.cache_clear()
    frames._unpacker.cache_clear()
    execute.warm()
    compiled = []
    monkeypatch.setattr(frames, "_function", lambda source, name: compiled.append(name))
    try:
        PlantCodec(execute.setup().matrix)
        EcuCodec(execute.setup().matrix)
    finally:  # nothing the stand-in made may stay in the caches
        monkeypatch.undo()
        frames._packer.cache_clear()
        frames._unpacker.cache_clear()
    assert compiled == []


@pytest.fixture(scope="module")
def local_cluster():
    """A real LocalCluster of two worker processes, shared by the Dask tests (it takes seconds to
    start). A task whose worker dies is lost at the first death (Dask's default retries it on
    other workers three times), and each worker holds only the task it runs, so that a death
    takes no innocent run with it: worker-saturation queues on the scheduler only task groups
    larger than twice the threads, so ``on_dask`` also submits no more tasks than there are
    workers."""
    import dask
    from dask import distributed  # noqa: F401 (its defaults in dask's config before they are changed)

    with dask.config.set({"distributed.scheduler.allowed-failures": 0, "distributed.scheduler.worker-saturation": 1.0}):
        cluster = execute.DaskExecutor("local", 2)
        try:
            yield cluster
        finally:
            cluster.close()


def on_dask(campaign, cluster, task=execute.execute):
    executor = cluster.client.get_executor(pure=False)  # run_all shuts down the one it is given
    out = execute.run_all(campaign.runs, executor, lambda: executor, task=task, in_flight=2)
    return [out.results[k] for k in sorted(out.results)]


@pytest.mark.slow
def test_the_json_report_is_byte_identical_across_worker_counts_and_on_dask(campaign, local_cluster, tmp_path):
    from dask import distributed  # the cluster extra, part of the test extra
    one = json_bytes(campaign, run(campaign, jobs=1)[0], tmp_path, "1.json")
    two = json_bytes(campaign, run(campaign, jobs=2)[0], tmp_path, "2.json")
    assert isinstance(local_cluster.client.cluster, distributed.LocalCluster) and local_cluster.workers == 2
    dask = json_bytes(campaign, on_dask(campaign, local_cluster), tmp_path, "dask.json")
    assert one == two == dask
    data = json.loads(one)
    assert "cpu_s" not in one.decode() and "wall_s" not in one.decode()
    assert [r["id"] for r in data["runs"]] == sorted(r.run_id for r in campaign.runs)


def dying_task(victim):
    # A nested function travels by value (cloudpickle), so Dask's spawned workers need not
    # import this test module.
    def task(spec):
        if spec.run_id == victim:
            os._exit(3)
        return execute.execute(spec)
    return task


@pytest.mark.slow
def test_a_dask_worker_that_dies_during_a_run_is_that_run_lost_and_the_campaign_goes_on(campaign, local_cluster):
    results = on_dask(campaign, local_cluster, dying_task("supply-pressure-low/002"))
    assert len(results) == len(campaign.runs) == 8
    errors = [r for r in results if r.status == "error"]
    assert [r.run_id for r in errors] == ["supply-pressure-low/002"]
    assert errors[0].error.startswith("the worker was lost: KilledWorker")
    assert all(r.verdicts and r.status in ("passed", "failed") for r in results if r is not errors[0])


def test_the_command_line_runs_a_campaign_and_repeats_the_single_run_its_summary_names(tmp_path, capsys):
    path = SCENARIOS_DIR / "campaigns" / "supply-spread.toml"
    text = path.read_text().replace('"../nominal/gear-shift.toml"', f'"{SCENARIOS_DIR / "supply-pressure-low.toml"}"')
    text = text.replace("steps = 5", "steps = 2").replace("steps = 4", "steps = 2").replace(
        "values = [0.10, 0.14, 0.20]", "values = [0.14]")
    small = tmp_path / "c.toml"
    small.write_text(text)
    status = main(["campaign", str(small), "--jobs", "2", "--json", str(tmp_path / "c.json"),
                   "--junit", str(tmp_path / "c.xml")])
    out = capsys.readouterr()
    assert status == 0 and "4 of 4 runs passed" in out.out
    assert "4/4 runs" in out.err  # the progress bar
    command = next(line.strip() for line in out.out.splitlines() if line.strip().startswith("epc-hil campaign"))
    run_id = command.split("--run ")[1]
    assert main(command.split()[1:]) == 0
    single = capsys.readouterr().out
    campaign_run = next(r for r in json.loads((tmp_path / "c.json").read_text())["runs"] if r["id"] == run_id)
    for v in campaign_run["expectations"]:
        assert f"PASS  {v['name']}: {v['detail']}" in single


def test_the_command_line_refuses_a_bad_campaign_before_running(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ndescription = "y"\nscenarios = ["nothing.toml"]\n')
    assert main(["campaign", str(bad), "--json", str(tmp_path / "out.json")]) == 1
    assert f"{bad}: scenarios[0]: 'nothing.toml' names no file" in capsys.readouterr().err
    assert not (tmp_path / "out.json").exists()


def test_the_nominal_gear_change_that_campaigns_vary_passes_on_the_nominal_plant():
    from epc_hil.plant.params import load_params
    from epc_hil.scenarios.format import load_scenario
    from epc_hil.scenarios.runner import run_scenario

    outcome = run_scenario(load_scenario(SCENARIOS_DIR / "nominal" / "gear-shift.toml"), load_params())
    assert outcome.passed and all(v.margin > 0 for v in outcome.verdicts)


@pytest.mark.slow
def test_ctrl_c_stops_the_command_cleanly_with_the_partial_report(tmp_path):
    import signal
    import subprocess
    import sys

    out = tmp_path / "partial.json"
    proc = subprocess.Popen([sys.executable, "-m", "epc_hil", "campaign", str(SCENARIOS_DIR / "campaigns" / "supply-spread.toml"),
                             "--jobs", "2", "--json", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:  # the progress bar: a line per tenth when stderr is not a terminal
        if " 6/60 runs" in line or " 12/60 runs" in line:
            break
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr
    data = json.loads(out.read_text())
    assert data["complete"] is False and 6 <= len(data["runs"]) < 60
    assert all(r["status"] != "error" for r in data["runs"])  # the runs in flight finished
    assert "interrupted after" in stdout


@pytest.mark.slow
def test_the_campaign_bench_gives_runs_per_second_the_speedup_and_the_real_time_factor(capsys):
    assert main(["bench", "--campaign", "--campaign-runs", "2", "--campaign-pairs", "3", "--jobs", "2", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["campaign"]
    assert r["one_worker"]["workers"] == 1 and r["n_workers"]["workers"] == 2
    assert r["speedup"] == pytest.approx(r["n_workers"]["runs_per_s"] / r["one_worker"]["runs_per_s"])
    assert len(r["speedups"]) == 3 and r["speedup"] == sorted(r["speedups"])[1]  # the pairs' median
    rtf = r["closed_loop"]
    assert rtf["periods"] == 2001 and rtf["rtf_cpu"] == pytest.approx(rtf["sim_seconds"] / rtf["cpu_s"])


USER_CAMPAIGN = {"name": "user", "description": "d", "scenarios": [str(SCENARIOS_DIR / "supply-pressure-low.toml")],
                 "vary": [{"key": "start.disturbances.U_sup", "values": [20.0, 28.0]}]}


@pytest.fixture()
def user_files(tmp_path):
    """A user's plant parameters and CAN matrix, outside the project, a campaign file, and the
    parameters and matrix loaded from them."""
    import shutil

    from epc_hil.codec.database import load
    from epc_hil.plant.params import load_params

    params = tmp_path / "plant.toml"
    params.write_text('[alpha]\nvalue = 0.3\nunit = "1"\nsource = "valves passing half the flow"\n')
    for name in ("epc.dbc", "epc_mapping.toml"):
        shutil.copy(SCENARIOS_DIR.parent / "dbc" / name, tmp_path / name)
    dbc, mapping = tmp_path / "epc.dbc", tmp_path / "epc_mapping.toml"
    small = tmp_path / "c.toml"
    small.write_text(f'name = "user"\ndescription = "d"\nscenarios = ["{SCENARIOS_DIR / "supply-pressure-low.toml"}"]\n'
                     '[[vary]]\nkey = "start.disturbances.U_sup"\nvalues = [20.0, 28.0]\n')
    return small, params, dbc, mapping, execute.Setup(load_params(overrides=params), load(dbc, mapping))


def verdicts_with(setup, campaign):
    """Each run's verdicts, run in this process with ``setup``."""
    execute.install(setup)
    try:
        return [execute.execute(spec).verdicts for spec in campaign.runs]
    finally:
        execute.install(None)


def test_the_command_line_runs_every_run_on_the_users_parameters_and_matrix(user_files, tmp_path, capsys):
    small, params, dbc, mapping, setup = user_files
    files = ["--params", str(params), "--dbc", str(dbc), "--mapping", str(mapping)]
    try:
        assert main(["campaign", str(small), "--jobs", "2", "--json", str(tmp_path / "user.json"), *files]) == 1
        assert main(["campaign", str(small), "--jobs", "2", "--json", str(tmp_path / "default.json")]) == 0
    finally:
        execute.install(None)
    out = capsys.readouterr().out
    user, default = (json.loads((tmp_path / f"{n}.json").read_text())["runs"] for n in ("user", "default"))
    assert user != default  # valves with half the flow do not fill the chamber in time
    expected = verdicts_with(setup, parse_campaign(USER_CAMPAIGN, small, setup.params, setup.matrix))
    assert [r["expectations"] for r in user] == expected
    # The command that repeats a run names the same files.
    assert f"--dbc {dbc} --mapping {mapping} --params {params} --run supply-pressure-low/000" in out


def test_a_bad_parameter_file_or_matrix_is_refused_before_anything_runs(user_files, tmp_path, capsys):
    small, params, *_ = user_files
    params.write_text('[V_d]\nvalue = -1.0\nunit = "m3"\nsource = "x"\n')
    assert main(["campaign", str(small), "--params", str(params), "--json", str(tmp_path / "out.json")]) == 1
    assert str(params) in capsys.readouterr().err
    assert main(["campaign", str(small), "--dbc", str(tmp_path / "none.dbc"), "--json", str(tmp_path / "out.json")]) == 1
    assert f"{tmp_path / 'none.dbc'}: no such DBC file" in capsys.readouterr().err
    assert not (tmp_path / "out.json").exists()


@pytest.mark.slow
def test_dask_workers_get_the_users_parameters_and_matrix_as_objects_not_paths(user_files, local_cluster):
    from epc_hil.codec.database import load
    from epc_hil.plant.params import load_params

    small, params, dbc, mapping, setup = user_files
    campaign = parse_campaign(USER_CAMPAIGN, small, setup.params, setup.matrix)
    expected = verdicts_with(setup, campaign)
    for path in (params, dbc, mapping):
        path.unlink()  # the workers cannot read them
    local_cluster.install(setup)
    try:
        assert [r.verdicts for r in on_dask(campaign, local_cluster)] == expected
    finally:
        local_cluster.install(execute.Setup(load_params(), load()))


def test_the_example_sensor_drift_passes_at_every_point_of_its_campaign():
    c = load_campaign(SCENARIOS_DIR / "campaigns" / "faults-over-supply.toml")
    runs = [r for r in c.runs if r.scenario == "position-sensor-drift"]
    results, _ = run(dataclasses.replace(c, runs=tuple(runs)))
    assert len(results) == 10
    assert [(r.run_id, r.status) for r in results if not r.passed] == []
