"""A campaign's runs: one run as a task, and the fan-out of the tasks over an executor.

Both executors are ``concurrent.futures.Executor``: a local process pool, or the one a Dask
``Client`` gives (``Client.get_executor()``), so there is one code path. A run is an
independent task with everything it needs in its ``RunSpec``; a run that raises is an error
result, a worker that dies takes only its run with it (a process pool breaks as a whole, so
the runs it had in flight are run again one by one in a fresh process to find the one that
killed it), and an interrupted campaign returns what had finished.
"""

import functools
import multiprocessing
import os
import signal
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, BrokenExecutor, Executor, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epc_hil.campaigns.format import RunSpec
from epc_hil.codec.database import Matrix, load
from epc_hil.errors import ConfigError
from epc_hil.plant.params import Params, load_params
from epc_hil.plant.state import D_NOMINAL, N_INPUTS
from epc_hil.scenarios.format import parse_scenario
from epc_hil.scenarios.report import Outcome, verdict_json
from epc_hil.plant.cases import initial_state
from epc_hil.runtime.loop import FROZEN
from epc_hil.scenarios.runner import run_scenario
from epc_hil.solver import make_stepper


@dataclass
class RunResult:
    """What a run gave; everything but ``cpu_s`` and ``wall_s`` is the same wherever it ran."""

    run_id: str
    scenario: str
    path: str
    values: dict
    status: str  # "passed", "failed" (an expectation, or the plant left its domain), "error"
    error: str | None = None  # why it stopped early, crashed or was lost
    t_end: float | None = None  # s of simulated time reached
    events: int = 0  # fault events
    verdicts: list[dict] = field(default_factory=list)  # as the scenario report has them
    figures: dict[str, float] = field(default_factory=dict)  # eventually: s from the window's opening
    cpu_s: float = 0.0
    wall_s: float = 0.0

    @property
    def passed(self) -> bool:
        return self.status == "passed"


@dataclass(frozen=True)
class Setup:
    """What every run of a campaign shares: the plant's base parameters (a run's ``params.*``
    values go on top) and the CAN matrix, loaded once, from the user's files, by the process
    that starts the campaign. Workers get the loaded objects, never the paths: forked workers
    inherit them, Dask workers are sent them (``DaskExecutor``), so a remote worker needs none
    of the user's files."""

    params: Params
    matrix: Matrix


@functools.cache
def _defaults() -> Setup:
    return Setup(load_params(), load())


_installed: Setup | None = None


def install(setup: Setup | None) -> None:
    """The parameters and matrix of the runs of this process (and of the workers it forks from
    now on); None: the defaults."""
    global _installed
    _installed = setup


def setup() -> Setup:
    return _installed or _defaults()


def run_one(spec: RunSpec, on_event=None) -> Outcome:
    """Run one spec on the virtual clock, as ``epc-hil scenarios run`` runs a file."""
    base = setup()
    params = base.params.replace(**spec.params) if spec.params else base.params
    return run_scenario(parse_scenario(spec.data, Path(spec.path)), params, "realtime", base.matrix,
                        on_event=on_event)


def execute(spec: RunSpec) -> RunResult:
    """The task of one run: its result, or an error result if it raised."""
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        outcome = run_one(spec)
        result = RunResult(spec.run_id, spec.scenario, spec.path, spec.values,
                           "passed" if outcome.passed else "failed", outcome.error, outcome.t_end,
                           len(outcome.records), [verdict_json(v) for v in outcome.verdicts],
                           figures(outcome))
    except Exception as exc:  # a run's bug is that run's result, not the campaign's end
        result = lost(spec, f"the run raised {type(exc).__name__}: {exc}")
    result.cpu_s, result.wall_s = time.process_time() - cpu, time.perf_counter() - wall
    return result


def figures(outcome: Outcome) -> dict[str, float]:
    """The key figures of a run: for each ``eventually`` that came true in time, how long it
    took from the window's opening (a disengagement time, say)."""
    return {x.name: x.within - v.margin for x, v in zip(outcome.scenario.expectations, outcome.verdicts)
            if x.kind == "eventually" and v.margin is not None}


def lost(spec: RunSpec, why: str) -> RunResult:
    return RunResult(spec.run_id, spec.scenario, spec.path, spec.values, "error", why)


def warm() -> None:
    """Compile (or load from numba's cache) the plant's and the reference ECU's code once,
    before fanning out, so that the workers load the cache instead of each compiling it; and
    import and build what a run imports and builds on first use, so that forked workers start
    with it (the codecs' packing functions are compiled once per process: 5 ms)."""
    import epc_hil.ecu.node  # noqa: F401 (the reference ECU of closed-loop runs)
    import epc_hil.emulator  # noqa: F401
    from epc_hil.codec.ecu_side import EcuCodec
    from epc_hil.codec.plant_side import PlantCodec
    from epc_hil.ecu.characteristic import Characteristic
    from epc_hil.ecu.control import PositionController

    base = setup()
    PositionController(clutch=Characteristic.of(base.params))  # their compiled code loads as they are built
    stepper = make_stepper("realtime", base.params, initial_state("engaged"))
    stepper.advance(np.zeros(N_INPUTS), D_NOMINAL.copy(), 1e-3)
    stepper.signals(np.zeros(N_INPUTS), D_NOMINAL.copy())
    PlantCodec(base.matrix)
    EcuCodec(base.matrix)


def _start_worker() -> None:
    # Ctrl-C reaches the whole process group: the parent stops the campaign, the workers
    # finish the run they have.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # What the worker inherited (some 150,000 objects: modules, numba's dispatchers, the
    # matrix) lives as long as it does: kept out of the collector's view, a full collection
    # walks only what the runs made, and does not write to the pages shared with the parent
    # (here a worker's first full collection took 190 ms of CPU, a tenth of its first 16 runs;
    # frozen, all its collections over them took 10 ms).
    FROZEN.for_good()


def process_pool(jobs: int) -> ProcessPoolExecutor:
    """A pool of ``jobs`` processes forked from this one, which has the compiled code loaded."""
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else None)
    return ProcessPoolExecutor(jobs, mp_context=context, initializer=_start_worker)


def default_jobs() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@dataclass
class Fanout:
    """The results of a campaign's runs, keyed by run id, and whether it was interrupted."""

    results: dict[str, RunResult]
    interrupted: bool = False


def run_all(specs, executor: Executor, fresh, on_result=None, task=execute, in_flight=None) -> Fanout:
    """Run every spec as a task on ``executor``; ``on_result(result)`` sees each as it comes.

    At most ``in_flight`` tasks are submitted at a time (default: all), so that a broken
    process pool has lost only those; ``fresh()`` makes a new executor after a break. (Dask's
    executor does not break: it reschedules a dead worker's task and gives up with an
    exception after a few deaths.)
    """
    queue, out = deque(specs), Fanout({})
    running: dict = {}
    limit = in_flight or len(queue) or 1

    def record(result: RunResult):
        out.results[result.run_id] = result
        if on_result is not None:
            on_result(result)

    try:
        while queue or running:
            while queue and len(running) < limit:
                spec = queue.popleft()
                running[executor.submit(task, spec)] = spec
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            broken = []
            for future in done:
                spec = running.pop(future)
                try:
                    record(future.result())
                except BrokenExecutor:
                    broken.append(spec)
                except Exception as exc:  # Dask's KilledWorker, a result that did not unpickle
                    record(lost(spec, f"the worker was lost: {type(exc).__name__}: {exc}"))
            if broken:
                # The pool is gone with everything it had: find the run that killed it.
                broken.extend(running.values())
                running.clear()
                executor.shutdown(wait=False)
                for spec in sorted(broken, key=lambda s: s.run_id):
                    record(_alone(spec, task))
                executor = fresh()
    except KeyboardInterrupt:
        out.interrupted = True
        for future in running:
            future.cancel()
        for future, spec in running.items():
            if not future.cancelled():
                try:
                    record(future.result())
                except BaseException:
                    pass
    finally:
        for future in running:
            future.cancel()
        # A pool with nothing left to run is joined: one let go of unjoined leaves its manager
        # thread to race the interpreter's exit, which then writes to a pipe already closed
        # ("Exception ignored ... OSError: Bad file descriptor" after a complete campaign).
        executor.shutdown(wait=not running)
    return out


def _alone(spec: RunSpec, task) -> RunResult:
    with process_pool(1) as pool:
        try:
            return pool.submit(task, spec).result()
        except BrokenExecutor:
            return lost(spec, "the worker process died during the run")


class DaskExecutor:
    """A Dask client's executor, on a ``LocalCluster`` (``address`` "local") or a running
    scheduler, whose workers run with ``setup`` (default: the defaults); ``close()`` lets go of
    both."""

    def __init__(self, address: str, jobs: int, setup: Setup | None = None):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError("--dask needs Dask: pip install 'epc-hil[cluster]'") from None
        self.cluster = None
        if address == "local":
            self.cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                        dashboard_address=None)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(address, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"--dask {address}: cannot reach the scheduler: {exc}") from None
        if setup is not None:
            self.install(setup)
        self.executor = self.client.get_executor(pure=False)

    def install(self, setup: Setup) -> None:
        """Run every task from now on with ``setup``, on every worker: those there now and those
        that join or restart later (a worker plugin). The objects travel pickled (by value
        where plain pickle cannot, as Dask does), not as paths."""
        from dask.distributed import WorkerPlugin

        class Install(WorkerPlugin):
            name = "epc-hil-campaign-setup"

            def __init__(self, shared: Setup):
                self.shared = shared

            def setup(self, worker):  # called on each worker as it starts or joins
                install(self.shared)

        self.client.register_plugin(Install(setup))

    @property
    def workers(self) -> int:
        return sum(self.client.nthreads().values())

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()
