"""``epc-hil run``: the emulator on a CAN bus, until stopped or for a given duration."""

import signal
import sys
from contextlib import contextmanager

from epc_hil.cli import _options
from epc_hil.cli._live import LiveViews, add_live_arguments
from epc_hil.cli._options import add_plant_arguments, plant_params, run_length, seconds
from epc_hil.errors import ConfigError, SimulationError
from epc_hil.files import check_outputs
from epc_hil.runtime.bus import bus_opener
from epc_hil.runtime.clock import use_fifo_scheduling
from epc_hil.runtime.summary import format_summary
from epc_hil.scenarios.runner import report_outcome


def add_subparser(subparsers) -> None:
    parser = subparsers.add_parser(
        "run",
        help="run the emulator on a CAN bus",
        description="Run the clutch actuator emulator on a CAN bus: receive valve commands, "
        "advance the plant every period, send sensor and status frames. Stops on Ctrl-C, "
        "SIGTERM or after --duration; the logs are closed and a summary printed either way.",
    )
    _options.add_bus(parser)
    _options.add_matrix(parser)
    add_plant_arguments(parser, "plant parameter TOML overriding entries of model/table7.toml")
    parser.add_argument("--scenario", help="fault scenario TOML to run")
    _options.add_reports(parser, prefix="with --scenario: ")
    parser.add_argument("--initial",
                        help="named initial plant state (default: engaged, the chamber exhausted)")
    _options.add_solver(parser)
    _options.add_period(parser)
    parser.add_argument("--duration", type=run_length, default=float("inf"), metavar="T",
                        help="simulated time to run, e.g. 30s (default: until stopped)")
    parser.add_argument("--clock", choices=("realtime", "virtual"), default="realtime",
                        help="pace on the wall clock, or run simulated time as fast as possible")
    _options.add_rt_priority(parser)
    parser.add_argument("--log", metavar="FILE",
                        help="log every frame; the suffix picks the format (.blf, .asc, .log)")
    _options.add_trace(parser, 100.0)
    parser.add_argument("--status-every", type=seconds, default=0.5, metavar="T",
                        help="wall time between live status lines (default: 0.5s)")
    add_live_arguments(parser)
    parser.set_defaults(func=_run)


def report_to_stderr(t: float, text: str) -> None:
    print(f"[{t:10.3f} s] {text}", file=sys.stderr)


def _run(args) -> int:
    from epc_hil.emulator import Emulator  # the plant: only for the commands that run one

    _check_files(args)
    if args.rt_priority is not None:
        use_fifo_scheduling(args.rt_priority)
    views = LiveViews(args)
    emulator = Emulator(
        bus_opener(args), dbc=args.dbc, mapping=args.mapping, params=plant_params(args), scenario=args.scenario,
        initial=args.initial, solver=args.solver, period=args.period, clock=args.clock, log=args.log,
        trace=args.trace, trace_rate=args.trace_rate, report=report_to_stderr, network=True,
        on_event=lambda record: print(record, file=sys.stderr))
    scenario = emulator.scenario
    duration = args.duration
    if scenario is not None and duration == float("inf"):
        # Whole periods, enough to reach the end of the file's last window.
        duration = scenario.periods * args.period
    print("\n".join([describe(emulator, args), *views.lines]), file=sys.stderr)
    live = _LiveStatus(sys.stderr)
    error = None
    try:
        with views, _stopped_by_signals(emulator), views.attached(emulator):
            emulator.run(duration, on_status=live, status_every=args.status_every)
    except SimulationError as exc:
        if scenario is None:
            raise
        error = exc  # the verdicts are decided at this time and written; the error is said last
    finally:
        live.end()
        print(format_summary(emulator.summary()))
        if (dropped := views.summary()) is not None:
            print(dropped)
    if scenario is None:
        return 0
    outcome = report_outcome(emulator.outcome(), args.json, args.junit)
    if error is not None:
        raise error
    return 0 if outcome.passed else 1


def _check_files(args) -> None:
    """Refuse report options without a scenario, and outputs naming an input or each other."""
    if args.scenario is None:
        for option in ("json", "junit"):
            if getattr(args, option):
                raise ConfigError(f"--{option} writes a scenario's verdicts: give --scenario FILE")
    check_outputs({"--dbc": args.dbc, "--mapping": args.mapping, "--params": args.params,
                   "--load-curve": args.load_curve, "--scenario": args.scenario},
                  {"--log": args.log, "--trace": args.trace, "--json": args.json, "--junit": args.junit})


def describe(emulator, args) -> str:
    """What the emulator listens for and sends, on which bus, at which period and clock."""
    codec, bus = emulator.codec, emulator.link.bus
    def line(direction, message, frame_id, note=""):
        cycle = f"every {message.cycle_time * 1e3:g} ms" if message.cycle_time else "on event"
        return f"  {direction} {message.name:<14} 0x{frame_id:08X} {cycle}{note}"
    any_source = " (any source address)" if codec.matrix.match_pgn else ""
    rx = [line("<-", box.message, box.message.frame_id, any_source if box.message.is_extended else "")
          for box in codec.receiver.inboxes.values()]
    tx = [line("->", box.message, box.arbitration_id) for box in codec.transmitter.outboxes.values()]
    return "\n".join([
        f"epc-hil run on {bus.channel_info}: period {args.period * 1e3:g} ms, {args.clock} clock, "
        f"{args.solver} solver, command timeout {codec.command_timeout * 1e3:g} ms",
        *rx, *tx,
        f"  log {args.log}" if args.log else "  no frame log (--log FILE.blf|.asc)",
    ])


class _LiveStatus:
    """One status line, rewritten in place on a terminal, appended otherwise."""

    def __init__(self, stream):
        self.stream, self._tty = stream, stream.isatty()

    def __call__(self, loop) -> None:
        s, link = loop.status(), loop.link
        line = (
            f"t {s['sim_time']:9.3f} s  cycles {loop.cycles}  overruns {s['overruns']}  "
            f"in {sum(loop.codec.counts.values())}  out {sum(loop.frames_out.values())}  "
            f"protection errors {loop.codec.protection_errors}"
            f"{'  COMMAND TIMEOUT' if loop.timed_out else ''}{'' if link.up else '  BUS DOWN'}"
        )
        self.stream.write(f"\r{line}\x1b[K" if self._tty else line + "\n")
        self.stream.flush()

    def end(self) -> None:
        if self._tty:
            self.stream.write("\n")


# The signals that end a run cleanly: Ctrl-C, kill, and a terminal or ssh session lost.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextmanager
def _stopped_by_signals(emulator):
    """SIGINT, SIGTERM and SIGHUP end the run after the current period, so the logs close cleanly."""
    def stop(signum, _frame):
        emulator.stop(signal.Signals(signum).name)

    previous = {s: signal.signal(s, stop) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
