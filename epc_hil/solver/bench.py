"""Benchmarks of the real-time solver: real-time factor, cost per period, start-up, soak.

Every figure comes from a run of random valve commands of the kind an ECU sends: each
valve holds a duty (off half of the time, else 20-100 %) for an exponentially distributed
time (mean ``HOLD_MEAN``), so valves open, close, land on their stops and rest on them.
Speed is measured on the calling thread; ``cpu`` figures count only this process's time on
its core, ``wall`` figures what a clock on the wall sees on a shared machine.
"""

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from epc_hil.errors import PlantDomainError
from epc_hil.plant import params as P
from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.params import load_params
from epc_hil.plant.state import (
    D_DOMAIN_HI, D_DOMAIN_LO, D_NOMINAL, N_INPUTS, STATE_NAMES, X, X_PST,
)
from epc_hil.solver.realtime import RealTimeStepper

PERIOD = 1e-3  # s
START = "engaged"  # eq. (80): valves closed, chamber at ambient, piston home
HOLD_MEAN = 0.05  # s, mean time a valve holds its duty
DIST_HOLD_MEAN = 0.5  # s, mean time the disturbances hold in the soak
# Beyond IC2 for the soak: low supply, a weak compressor, extreme temperatures.
D_BEYOND_LO = np.array([8.0, 3.0e5, 200.0, 0.80e5, 200.0])
D_BEYOND_HI = np.array([40.0, 14.0e5, 400.0, 1.10e5, 420.0])
# The piston's stops are springs that yield a little: 1 mm would take 100 kN, three times
# what 14 bar can push. An armature's limit is its pole face (zero air gap).
TRAVEL_MARGIN = 1e-3  # m


def random_duties(rng: np.random.Generator, n: int, dt: float) -> np.ndarray:
    """n periods of ECU-like duty commands, shape (n, 4)."""
    u = np.zeros((n, N_INPUTS))
    for k in range(N_INPUTS):
        t = 0
        while t < n:
            hold = max(1, int(rng.exponential(HOLD_MEAN) / dt))
            u[t:t + hold, k] = 0.0 if rng.random() < 0.5 else rng.uniform(0.2, 1.0)
            t += hold
    return u


def random_disturbances(rng: np.random.Generator, n: int, dt: float) -> np.ndarray:
    """n periods of disturbance steps, shape (n, 5): two thirds inside IC2, a third beyond it."""
    d = np.empty((n, len(D_NOMINAL)))
    t = 0
    while t < n:
        hold = max(1, int(rng.exponential(DIST_HOLD_MEAN) / dt))
        lo, hi = (D_DOMAIN_LO, D_DOMAIN_HI) if rng.random() < 2 / 3 else (D_BEYOND_LO, D_BEYOND_HI)
        d[t:t + hold] = rng.uniform(lo, hi)
        t += hold
    return d


def realtime_factor(sim_seconds: float = 600.0, dt: float = PERIOD, seed: int = 1) -> dict:
    """Simulated seconds per second over a long run of random valve commands at nominal d."""
    stepper = RealTimeStepper(load_params(), INITIAL_STATES[START])
    n = int(round(sim_seconds / dt))
    u = random_duties(np.random.default_rng(seed), n, dt)
    d = D_NOMINAL.copy()
    stepper.advance(u[0], d, dt)  # compiled or loaded from the cache before the clock starts
    advance = stepper.advance
    wall, cpu = time.perf_counter(), time.process_time()
    for k in range(n):
        advance(u[k], d, dt)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return {"sim_seconds": n * dt, "period": dt, "rtf_wall": n * dt / wall, "rtf_cpu": n * dt / cpu}


def all_switching(n: int, dt: float, every: float = 0.015) -> np.ndarray:
    """n periods of all four valves switched on and off together every ``every`` seconds:
    they are nearly always moving, the solver's most expensive case."""
    on = (np.arange(n) * dt // every) % 2 == 0
    return np.repeat(on[:, None], N_INPUTS, axis=1).astype(float)


def step_cost(calls: int = 20_000, dt: float = PERIOD, seed: int = 2, worst: bool = False) -> dict:
    """Wall time of single advance() calls (the timer's own cost included), in microseconds,
    under random commands or (``worst``) all valves switching together."""
    stepper = RealTimeStepper(load_params(), INITIAL_STATES[START])
    u = all_switching(calls, dt) if worst else random_duties(np.random.default_rng(seed), calls, dt)
    d = D_NOMINAL.copy()
    stepper.advance(u[0], d, dt)
    cost = np.empty(calls)
    clock, advance = time.perf_counter_ns, stepper.advance
    for k in range(calls):
        t0 = clock()
        advance(u[k], d, dt)
        cost[k] = clock() - t0
    cost *= 1e-3
    return {"calls": calls, "period": dt, "commands": "all switching" if worst else "random",
            "median_us": float(np.median(cost)),
            "p99_us": float(np.percentile(cost, 99)), "max_us": float(cost.max()),
            "share_of_period_median": float(np.median(cost)) * 1e-6 / dt}


_STARTUP_PROBE = """
import json, time
t0 = time.perf_counter()
import numpy as np
from epc_hil.plant.params import load_params
from epc_hil.solver.realtime import RealTimeStepper
from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.state import D_NOMINAL
t1 = time.perf_counter()
stepper = RealTimeStepper(load_params(), INITIAL_STATES["engaged"])
t2 = time.perf_counter()
stepper.advance(np.array([1.0, 0.0, 0.0, 0.0]), D_NOMINAL.copy(), 1e-3)
t3 = time.perf_counter()
stepper.advance(np.array([1.0, 0.0, 0.0, 0.0]), D_NOMINAL.copy(), 1e-3)
t4 = time.perf_counter()
print(json.dumps({"imports_s": t1 - t0, "construct_s": t2 - t1, "first_advance_s": t3 - t2,
                  "second_advance_s": t4 - t3}))
"""


def startup() -> dict:
    """Start-up of a fresh interpreter: without a compilation cache (cold), then with it (warm)."""
    with tempfile.TemporaryDirectory(prefix="epc-hil-numba-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        runs = {}
        for name in ("cold", "warm"):
            out = subprocess.run([sys.executable, "-c", _STARTUP_PROBE], env=env, check=True,
                                 capture_output=True, text=True).stdout
            runs[name] = json.loads(out)
    return runs


def check_physical(xs: np.ndarray, p: np.ndarray, t: np.ndarray) -> None:
    """Raise PlantDomainError at the first row of ``xs`` (states at times ``t``) with a
    negative current, an armature through its pole face or seat, or a piston far beyond its stops."""
    lo, hi = np.full(len(STATE_NAMES), -np.inf), np.full(len(STATE_NAMES), np.inf)
    for k in range(N_INPUTS):
        g_res = p[P.valve_index(k, P.G0)] - p[P.valve_index(k, P.X_LIM2)]
        lo[3 * k] = 0.0
        lo[3 * k + X] = p[P.valve_index(k, P.X_LIM1)] - g_res
        hi[3 * k + X] = p[P.valve_index(k, P.G0)]
    lo[X_PST], hi[X_PST] = p[P.X_LIM1_PST] - TRAVEL_MARGIN, p[P.X_LIM2_PST] + TRAVEL_MARGIN
    bad = (xs < lo) | (xs > hi)
    if bad.any():
        row, j = np.argwhere(bad)[0]
        raise PlantDomainError(STATE_NAMES[j], float(xs[row, j]), float(t[row]),
                               f"outside its physical range [{lo[j]:g}, {hi[j]:g}]")


def soak(sim_seconds: float = 3600.0, dt: float = PERIOD, seed: int = 3, chunk: float = 60.0) -> dict:
    """Random valve commands and disturbance steps inside and beyond IC2 for ``sim_seconds``.

    Every period's state is checked: finite, gas in the chamber and its temperature in
    range by the stepper itself, currents and strokes here; the first violation raises
    PlantDomainError naming the state and the time. Returns the extremes the run reached.
    """
    stepper = RealTimeStepper(load_params(), INITIAL_STATES[START])
    rng = np.random.default_rng(seed)
    n_chunk = int(round(chunk / dt))
    n_total = int(round(sim_seconds / dt))
    xs = np.empty((n_chunk, len(STATE_NAMES)))
    t = np.empty(n_chunk)
    x_min, x_max = stepper.x.copy(), stepper.x.copy()
    d_min, d_max = np.full(len(D_NOMINAL), np.inf), np.full(len(D_NOMINAL), -np.inf)
    wall = time.perf_counter()
    done = 0
    while done < n_total:
        n = min(n_chunk, n_total - done)
        u, d = random_duties(rng, n, dt), random_disturbances(rng, n, dt)
        for k in range(n):
            stepper.advance(u[k], d[k], dt)
            xs[k] = stepper.x
            t[k] = stepper.t
        check_physical(xs[:n], stepper.p, t[:n])
        np.minimum(x_min, xs[:n].min(axis=0), out=x_min)
        np.maximum(x_max, xs[:n].max(axis=0), out=x_max)
        np.minimum(d_min, d.min(axis=0), out=d_min)
        np.maximum(d_max, d.max(axis=0), out=d_max)
        done += n
    return {
        "sim_seconds": done * dt, "wall_seconds": time.perf_counter() - wall,
        "state_min": dict(zip(STATE_NAMES, x_min.tolist())),
        "state_max": dict(zip(STATE_NAMES, x_max.tolist())),
        "disturbance_min": d_min.tolist(), "disturbance_max": d_max.tolist(),
    }
