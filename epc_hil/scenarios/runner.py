"""Running scenario files on the virtual clock, and the checks the command line offers."""

from pathlib import Path

from epc_hil.codec.database import Matrix
from epc_hil.errors import ConfigError
from epc_hil.paths import SCENARIOS_DIR as EXAMPLES
from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.state import D_NOMINAL
from epc_hil.runtime.build import make_stepper
from epc_hil.runtime.log import PlantTrace
from epc_hil.scenarios.closed_loop import run_closed_loop
from epc_hil.scenarios.engine import ScenarioRun, check_faults
from epc_hil.scenarios.faults import FaultContext
from epc_hil.scenarios.format import Scenario, load_scenario
from epc_hil.scenarios.offline import run_offline, sent_messages
from epc_hil.scenarios.report import Outcome, summary_lines, write_json, write_junit


def scenario_files(paths) -> list[Path]:
    """The ``.toml`` files named, or found in the directories named (default: the examples)."""
    files = []
    for path in map(Path, paths or [EXAMPLES]):
        if path.is_dir():
            files.extend(sorted(path.glob("*.toml")))
        else:
            files.append(path)
    if not files:
        raise ConfigError(f"no scenario files in {', '.join(map(str, paths or [EXAMPLES]))}")
    return files


def offline_stepper(params, solver: str = "realtime"):
    """The plant stepper of a scenario run, as live runs build it (the scenario sets the state)."""
    return make_stepper(solver, params, INITIAL_STATES["engaged"])


def check(path, p, messages: frozenset[str]) -> Scenario:
    """Load and validate a file completely, against the plant's parameters ``p`` and the bus."""
    return check_scenario(load_scenario(path), p, messages)


def check_scenario(scenario: Scenario, p, messages: frozenset[str]) -> Scenario:
    """Validate what a parsed file's faults would do to the plant's parameters ``p`` and the bus."""
    check_faults(scenario, FaultContext(d=D_NOMINAL.copy(), p=p.copy(), p_base=p, messages=messages))
    return scenario


def timeline(scenario: Scenario) -> list[str]:
    """The file as a reader wants to see it: when, what, and what is expected."""
    lines = []
    for e in scenario.events:
        when = (f"at {e.at:g} s" if e.at is not None else
                f"when {e.when.text}" if e.when is not None else f"on host trigger {e.trigger}")
        what = f"clear {e.clear}" if e.kind is None else e.kind.name + "".join(f" {k}={v!r}" for k, v in e.params.items())
        lines.append(f"  {when:>28}  {what}{f' for {e.duration:g} s' if e.duration else ''}  [{e.id}]")
    for x in scenario.expectations:
        lines.append(f"  expect {x.kind} {x.condition.text}  ({x.name})")
    return lines


def run_scenario(scenario: Scenario, stepper, matrix: Matrix | None = None, on_event=None,
                 trace: PlantTrace | None = None) -> Outcome:
    """Run on the virtual clock: against the reference ECU on an in-process bus if the file
    has an ``[ecu]`` program, else with its ``[[commands]]`` playing the ECU; ``trace``
    records the plant (and is closed at the end)."""
    if scenario.ecu is not None:
        return run_closed_loop(scenario, stepper, matrix, on_event=on_event, trace=trace)
    try:
        on_period = None if trace is None else (lambda t, x, u, d, sensed: trace.sample(t, x, u, d))
        return run_offline(scenario, stepper, matrix, on_event=on_event, on_period=on_period)
    finally:
        if trace is not None:
            trace.close()


def run_files(paths, make_stepper, matrix: Matrix | None = None, json_path=None, junit_path=None,
              trace: tuple[str, float, str] | None = None, echo=print) -> list[Outcome]:
    """Run each file on a fresh stepper; print events and verdicts; write the reports.

    ``trace`` is (path, interval, option) of a CSV trace of the plant of a single file. Every
    file is read and checked before the trace is opened and the first runs; a scenario whose
    plant or solver fails is a failed scenario, and the others run."""
    files = scenario_files(paths)
    if trace is not None and len(files) != 1:
        raise ConfigError(f"a plant trace records one scenario, not {len(files)}")
    scenarios = [load_scenario(path) for path in files]
    first = make_stepper()
    messages = sent_messages(matrix)
    for scenario in scenarios:
        check_faults(scenario, FaultContext(d=D_NOMINAL.copy(), p=first.p.copy(), p_base=first.p, messages=messages))
    trace = PlantTrace(*trace) if trace is not None else None
    outcomes = []
    for n, (path, scenario) in enumerate(zip(files, scenarios)):
        echo(f"== {scenario.name} ({path}): {scenario.description}")
        outcome = run_scenario(scenario, first if n == 0 else make_stepper(), matrix,
                               on_event=lambda r: echo(str(r)), trace=trace)
        outcomes.append(outcome)
        for line in summary_lines(outcome):
            echo(line)
    write_reports(outcomes, json_path, junit_path)
    return outcomes


def write_reports(outcomes: list[Outcome], json_path=None, junit_path=None) -> None:
    if json_path:
        write_json(outcomes, json_path)
    if junit_path:
        write_junit(outcomes, junit_path)


def finish_run(run: ScenarioRun, t_end: float, json_path=None, junit_path=None, echo=print,
               error: Exception | None = None) -> Outcome:
    """Close a run the period loop drove (``epc-hil run --scenario``): verdicts and reports;
    ``error`` is what ended it early."""
    outcome = Outcome(run.scenario, run.finish(t_end), run.records, t_end, None if error is None else str(error))
    for line in summary_lines(outcome):
        echo(line)
    write_reports([outcome], json_path, junit_path)
    return outcome
