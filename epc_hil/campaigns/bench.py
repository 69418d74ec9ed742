"""``epc-hil bench --campaign``: how fast campaigns run here.

Runs per second of the first runs of ``scenarios/campaigns/supply-spread.toml`` (closed-loop
gear changes against the reference ECU) on a process pool of one worker and of N, the speed-up
between them, and the real-time factor of one closed-loop run by the CPU time of the process
that runs it (so that other load on a shared machine counts less than by the wall clock).
"""

import os
import time

from epc_hil.campaigns import execute
from epc_hil.campaigns.format import load_campaign
from epc_hil.errors import EpcHilError
from epc_hil.paths import SCENARIOS_DIR

CAMPAIGN = SCENARIOS_DIR / "campaigns" / "supply-spread.toml"


def throughput(specs, jobs: int) -> dict:
    started = time.perf_counter()
    out = execute.run_all(specs, execute.process_pool(jobs), lambda: execute.process_pool(jobs), in_flight=2 * jobs)
    wall = time.perf_counter() - started
    errors = [r for r in out.results.values() if r.status == "error"]
    if errors:
        raise EpcHilError(f"the bench's run {errors[0].run_id} ended in an error: {errors[0].error}")
    return {"workers": jobs, "runs": len(specs), "wall_s": wall, "runs_per_s": len(specs) / wall}


def realtime_factor(spec, repeats: int = 3) -> dict:
    """The best of ``repeats`` runs of one closed-loop run, by this process's CPU time."""
    best = None
    for _ in range(repeats):
        cpu, wall = time.process_time(), time.perf_counter()
        outcome = execute.run_one(spec)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        if best is None or cpu < best[0]:
            best = (cpu, wall)
    periods = round(outcome.scenario.duration / outcome.scenario.period) + 1
    cpu, wall = best
    return {"run": spec.run_id, "sim_seconds": outcome.t_end, "periods": periods, "cpu_s": cpu, "wall_s": wall,
            "rtf_cpu": outcome.t_end / cpu, "rtf_wall": outcome.t_end / wall, "us_per_period_cpu": 1e6 * cpu / periods}


def measure(runs: int = 16, jobs: int | None = None, pairs: int = 3) -> dict:
    """The speed-up is the median of ``pairs`` interleaved pairs (one worker, then ``jobs``):
    a run costs a tenth of a second, so that one pair moves by a fifth with what else the
    machine does; the pair that gave the median gives the runs per second."""
    if runs < 1 or pairs < 1:
        raise EpcHilError(f"the campaign bench needs at least one run and one pair, not {runs} and {pairs}")
    jobs = jobs or execute.default_jobs()
    specs = load_campaign(CAMPAIGN).runs[:runs]
    execute.warm()
    measured = sorted(((throughput(specs, 1), throughput(specs, jobs)) for _ in range(pairs)),
                      key=lambda pair: pair[1]["runs_per_s"] / pair[0]["runs_per_s"])
    one, many = measured[(len(measured) - 1) // 2]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return {"campaign": str(CAMPAIGN), "one_worker": one, "n_workers": many,
            "speedup": many["runs_per_s"] / one["runs_per_s"],
            "speedups": [m["runs_per_s"] / o["runs_per_s"] for o, m in measured],
            "closed_loop": realtime_factor(specs[0]), "load_average_1min": load}


def report(r: dict) -> str:
    one, many, rtf = r["one_worker"], r["n_workers"], r["closed_loop"]
    return "\n".join([
        f"campaign: {one['runs']} closed-loop runs of {r['campaign']} (load average {r['load_average_1min']:.1f})",
        f"  1 worker     {one['runs_per_s']:6.2f} runs/s ({one['wall_s']:.1f} s)",
        f"  {many['workers']} workers    {many['runs_per_s']:6.2f} runs/s ({many['wall_s']:.1f} s): "
        f"speed-up {r['speedup']:.2f} (the median of {len(r['speedups'])} pairs: "
        f"{min(r['speedups']):.2f}-{max(r['speedups']):.2f})",
        f"  one run ({rtf['run']}, {rtf['sim_seconds']:g} s): {rtf['rtf_cpu']:.1f} x real time by its CPU time "
        f"({rtf['us_per_period_cpu']:.1f} us per period), {rtf['rtf_wall']:.1f} x by the wall clock",
    ])
