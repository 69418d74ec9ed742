"""``epc-hil replay``: a recorded bench log's commands played into the model, and the model
held against the actuator's recorded sensor frames (eqs. 83-86, the layout of Table 9).

The model starts at the log's first frame, in ``--initial`` state; each command frame drives
it from the first period boundary at or after its time stamp, as on a live bus. The model's
frames (and the commands it took in) go to ``--log``, its states to ``--trace``. See
docs/live.md.
"""

import json
import sys
from pathlib import Path

import can

from epc_hil.cli import _options
from epc_hil.cli._live import LiveViews, add_live_arguments
from epc_hil.cli._options import add_plant_arguments, plant_params, rate
from epc_hil.cli.run import _stopped_by_signals
from epc_hil.cli.validate import ERROR_HEAD, error_columns
from epc_hil.errors import ConfigError
from epc_hil.files import check_outputs, pyplot, save_figure, write_file
from epc_hil.plant.state import OUTPUT_NAMES, VALVES
from epc_hil.runtime.replay import Player, compare, open_log
from epc_hil.runtime.summary import format_summary
from epc_hil.trace import total

def add_subparser(subparsers) -> None:
    parser = subparsers.add_parser(
        "replay", help="play a recorded log's commands into the model; --compare it with the recording",
        description=__doc__)
    parser.add_argument("logs", nargs="+", metavar="LOG", help="frame log: .blf, .asc or .log (candump)")
    parser.add_argument("--clock", choices=("virtual", "realtime"), default="virtual",
                        help="as fast as possible, or at the log's own pace (default: %(default)s)")
    parser.add_argument("--compare", action="store_true",
                        help="the error of each output against the recorded sensor frames, in Table 9's layout")
    parser.add_argument("--plot", metavar="FILE.png", help="with --compare: recording and model overlaid "
                        "({log} is replaced by the log's name)")
    parser.add_argument("--json", metavar="FILE", help="write the counts and errors as JSON")
    parser.add_argument("--log", default="out/{log}.model.blf", metavar="FILE",
                        help="the model's frames ({log}: the log's name; default: %(default)s)")
    parser.add_argument("--trace", default="out/{log}.model.csv", metavar="FILE.csv",
                        help="the model's states (default: %(default)s)")
    parser.add_argument("--trace-rate", type=rate, default=1000.0, metavar="HZ",
                        help="rows per simulated second in --trace (default: %(default)s)")
    _options.add_matrix(parser)
    add_plant_arguments(parser, "the model's parameters: TOML overriding entries of model/table7.toml")
    parser.add_argument("--initial", help="named initial plant state (default: engaged)")
    _options.add_solver(parser)
    _options.add_period(parser)
    live = parser.add_argument_group("watching the replay (with --clock realtime, at the log's pace)")
    add_live_arguments(live)
    parser.set_defaults(func=_replay)


def _names(template: str | None, logs: list[Path]) -> list[Path | None]:
    if template is None:
        return [None] * len(logs)
    if len(logs) > 1 and "{log}" not in template:
        raise ConfigError(f"{template}: several logs need '{{log}}' in the file name")
    return [Path(template.replace("{log}", log.stem)) for log in logs]


def _replay(args) -> int:
    logs = [Path(p) for p in args.logs]
    readers = [open_log(p) for p in logs]  # every log checked before anything is written
    if args.plot and not args.compare:
        raise ConfigError("--plot needs --compare")
    # The views are opened first, so that a bad address or a port in use is refused before anything is written.
    with LiveViews(args) as views:
        outputs = list(zip(_names(args.log, logs), _names(args.trace, logs), _names(args.plot, logs)))
        for path in (p for out in outputs for p in out if p is not None):
            path.parent.mkdir(parents=True, exist_ok=True)
        check_outputs({"--dbc": args.dbc, "--mapping": args.mapping, "--params": args.params,
                       "--load-curve": args.load_curve, **{f"LOG {log}": log for log in logs}},
                      {**{f"--log ({log.name})": p[0] for log, p in zip(logs, outputs)},
                       **{f"--trace ({log.name})": p[1] for log, p in zip(logs, outputs)},
                       **{f"--plot ({log.name})": p[2] for log, p in zip(logs, outputs)}, "--json": args.json})
        if views.lines:
            print("\n".join(views.lines), file=sys.stderr, flush=True)
        results = {}
        for log, reader, (log_out, trace_out, plot_out) in zip(logs, readers, outputs):
            print(f"== {log}", flush=True)
            result = replay_one(reader, args, log_out, trace_out, views)
            results[str(log)] = result
            print(_counts(result))
            if args.compare and plot_out is not None:
                _plot(result["player"], plot_out, log.name)
                print(f"plot: {plot_out}")
    if args.compare:
        print(_table(results))
    if args.json:
        write_file(args.json, json.dumps({k: _jsonable(r) for k, r in results.items()}, indent=2), "--json")
    return 0


def replay_one(reader, args, log_out, trace_out, views) -> dict:
    from epc_hil.emulator import Emulator  # the plant: only for the commands that run one

    emulator = Emulator(dbc=args.dbc, mapping=args.mapping, params=plant_params(args), initial=args.initial,
                        solver=args.solver, period=args.period, clock=args.clock, log=log_out, trace=trace_out,
                        trace_rate=args.trace_rate, network=False)  # a model of the recording: no address claim
    player_bus = can.Bus(interface="virtual", channel=emulator.channel)
    player = Player(reader, player_bus, emulator.codec.matrix,
                    report=lambda text: print(f"  {text}", file=sys.stderr))
    player.start()
    emulator.observers.append(player)
    try:
        with _stopped_by_signals(emulator), views.attached(emulator):
            emulator.run()
    finally:
        player_bus.shutdown()
    result = {"player": player, "summary": emulator.summary(), "log": log_out, "trace": trace_out}
    if args.compare:
        result["errors"] = compare(player.recording, player.modelled)
    return result


def _counts(result: dict) -> str:
    p, s = result["player"], result["summary"]
    c = p.counts
    # Every frame of the log passes the recording's codec first: the commands are not for it.
    recorded = {k: v for k, v in p.recorded.counts.items() if v and k not in ("ok", "not_for_us")}
    lines = [
        f"  log: {c['frames']} frames over {p.duration:.3f} s: {c['played']} played into the model, "
        f"{c['recorded']} of the actuator's; {c['out_of_order']} out of order, "
        f"{'an unreadable or cut tail' if c['unreadable'] else 'read to its end'}"
        + (f"; {c['bad_lines']} bad lines passed over (lines {_first(p.bad_lines)})" if c["bad_lines"] else ""),
        "  commands taken in: " + (_join(s["frames_in"]) or "none") + f"; command timeouts {s['command_timeouts']}",
        "  actuator's frames: " + (f"{p.recorded.counts['ok']} valid, " if p.recorded.counts["ok"] else "none valid, ")
        + (_join(recorded) or "no bad ones"),
        "  gaps (silent > 2 cycle times): " + ("  ".join(
            f"{name} {g.count} (longest {g.longest * 1e3:.1f} ms at {g.at:.3f} s)" for name, g in p.gaps.items())
            or "none"),
        "  model: " + format_summary(s).split("\n", 1)[0],
    ]
    for what in ("log", "trace"):
        if result[what] is not None:
            lines.append(f"  model's {'frames' if what == 'log' else 'states'}: {result[what]}")
    return "\n".join(lines)


def _first(numbers: list[int], shown: int = 10) -> str:
    more = f" and {len(numbers) - shown} more" if len(numbers) > shown else ""
    return ", ".join(map(str, numbers[:shown])) + more


def _join(counts: dict) -> str:
    return "  ".join(f"{k} {v}" for k, v in counts.items() if v)


def _table(results: dict) -> str:
    """Table 9's layout: one row per log, the recording as the reference."""
    head = f"{'k':>2}  {'log':24s}{ERROR_HEAD}"
    lines = ["Errors (%) of the model against the recorded sensor frames, eqs. (83)-(86)", head, "-" * len(head)]
    partials = []
    for k, (name, r) in enumerate(results.items(), start=1):
        e = r["errors"]
        partials.append(e.partial)
        lines.append(f"{k:2d}  {Path(name).name[:24]:24s}{error_columns(e.e, e.partial)}")
    lines += ["-" * len(head), f"{'total':28s}" + " " * 8 * len(OUTPUT_NAMES) + f"{100 * total(partials):9.3f}"]
    return "\n".join(lines)


def _jsonable(result: dict) -> dict:
    p = result["player"]
    out = {"counts": p.counts, "bad_lines": p.bad_lines, "duration": p.duration, "recorded": p.recorded.counts,
           "gaps": {n: vars(g) for n, g in p.gaps.items()},
           "summary": {k: v for k, v in result["summary"].items() if k not in ("lateness", "execution")}}
    if "errors" in result:
        out["errors"] = {"outputs": result["errors"].e, "partial": result["errors"].partial}
    return out


def _plot(player: Player, path: Path, title: str) -> None:
    plt = pyplot()
    panels = (("p_ch", "p_ch [bar]", 1e-5), ("x_pst", "x_pst [mm]", 1e3), ("i_{v}", "i [A]", 1.0))
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True, constrained_layout=True)
    for ax, (column, label, scale) in zip(axes, panels):
        for n, name in enumerate(column.format(v=v) for v in (VALVES if "{v}" in column else ("",))):
            colour = f"C{n}"
            for series, style, who in ((player.recording, "-", "recorded"), (player.modelled, "--", "model")):
                t, y = series.column(name)
                ax.plot(t, y * scale, style, color=colour, lw=1, label=f"{name} {who}")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1].set_xlabel("time from the log's first frame [s]")
    axes[0].set_title(f"{title}: recorded (solid) and model (dashed)")
    save_figure(fig, path)
