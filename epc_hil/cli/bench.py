"""``epc-hil bench``: speed figures of the emulator's parts, as text or one JSON object.

Each section is one flag and one function returning a dict; ``--json`` prints them merged
into one object keyed by section, so that a CI job can track every figure. The flags pick
the sections; with none, the plant section runs (``--plant --soak`` for both).
"""

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable

from epc_hil.cli import _options
from epc_hil.cli._live import LiveViews, add_live_arguments


@dataclasses.dataclass(frozen=True)
class Section:
    flag: str
    help: str
    run: Callable[[argparse.Namespace], dict]
    text: Callable[[dict], str]


def _plant(args: argparse.Namespace) -> dict:
    from epc_hil.solver import bench as plant_bench  # numba: only for the commands that need it

    return {
        "realtime_factor": plant_bench.realtime_factor(args.seconds),
        "advance_1ms": plant_bench.step_cost(args.calls),
        "advance_1ms_all_switching": plant_bench.step_cost(args.calls, worst=True),
        "startup": plant_bench.startup(),
    }


def _plant_text(r: dict) -> str:
    rtf, start = r["realtime_factor"], r["startup"]
    lines = [
        f"plant, real-time solver, {rtf['sim_seconds']:g} s of random valve commands at "
        f"{rtf['period'] * 1e3:g} ms:",
        f"  real-time factor    {rtf['rtf_cpu']:8.0f} x on its core "
        f"({rtf['rtf_wall']:.0f} x by the wall clock)",
    ]
    for key, what in (("advance_1ms", "random commands"),
                      ("advance_1ms_all_switching", "all valves switching")):
        cost = r[key]
        lines.append(f"  one advance, {what:20s} median {cost['median_us']:.2f} us, "
                     f"p99 {cost['p99_us']:.2f} us, max {cost['max_us']:.1f} us over {cost['calls']} calls "
                     f"({100 * cost['share_of_period_median']:.2f} % of the period)")
    for name, s in start.items():
        lines.append(f"  start-up, {name:4s}     imports {s['imports_s']:.2f} s, "
                     f"stepper {s['construct_s']:.3f} s, first advance {s['first_advance_s']:.2f} s, "
                     f"next {1e6 * s['second_advance_s']:.0f} us")
    return "\n".join(lines)


def _soak(args: argparse.Namespace) -> dict:
    from epc_hil.solver import bench as plant_bench

    return plant_bench.soak(args.soak)


def _soak_text(r: dict) -> str:
    lo, hi = r["state_min"], r["state_max"]
    return "\n".join([
        f"soak: {r['sim_seconds']:g} s simulated in {r['wall_seconds']:.1f} s, random valve commands and "
        "disturbance steps inside and beyond IC2: every state finite and physical",
        f"  supply {r['disturbance_min'][0]:.1f}-{r['disturbance_max'][0]:.1f} V, "
        f"{r['disturbance_min'][1] / 1e5:.2f}-{r['disturbance_max'][1] / 1e5:.2f} bar",
        f"  p_ch {lo['p_ch'] / 1e5:.3f}-{hi['p_ch'] / 1e5:.3f} bar, x_pst {1e3 * lo['x_pst']:.3f}-"
        f"{1e3 * hi['x_pst']:.3f} mm, currents up to "
        + ", ".join(f"{hi[n]:.2f}" for n in ("i_sl", "i_bl", "i_se", "i_be")) + " A",
    ])


def _loop(args: argparse.Namespace) -> dict:
    from epc_hil.runtime import bench as loop_bench

    with LiveViews(args) as views:
        if views.lines:
            print("\n".join(views.lines), file=sys.stderr, flush=True)
        return loop_bench.measure(loop_bench.bench_bus(args), args.loop_seconds, args.loop_period,
                                  targets=not loop_bench.in_user_mode_linux(), rt_priority=args.rt_priority,
                                  attach=views.attached)


def _loop_text(r: dict) -> str:
    from epc_hil.runtime.bench import format_bench

    return format_bench(r)


def _codec(args: argparse.Namespace) -> dict:
    from epc_hil.codec import bench as codec_bench

    return codec_bench.measure()


def _codec_text(r: dict) -> str:
    from epc_hil.codec.bench import report

    return report(r)


def _campaign(args: argparse.Namespace) -> dict:
    from epc_hil.campaigns import bench as campaign_bench

    return campaign_bench.measure(args.campaign_runs, args.jobs, args.campaign_pairs)


def _campaign_text(r: dict) -> str:
    from epc_hil.campaigns.bench import report

    return report(r)


def _flood(args: argparse.Namespace) -> dict:
    from epc_hil.runtime import flood

    results = {"virtual": flood.virtual_flood(args.flood_junk), "rate": flood.rate_flood(args.flood_rate)}
    if args.interface == "socketcan":
        results["cangen"] = flood.cangen_flood(args.channel or "vcan0")
    return results


def _flood_text(r: dict) -> str:
    from epc_hil.runtime.flood import format_flood

    return format_flood(r)


SECTIONS = {
    "plant": Section("--plant", "the real-time solver: real-time factor, cost of one advance, start-up",
                     _plant, _plant_text),
    "soak": Section("--soak", "a soak of SECONDS simulated (default 3600) of random commands and "
                    "disturbances", _soak, _soak_text),
    "loop": Section("--loop", "the period loop with an ECU peer against the bare pacing loop (the floor): "
                    "lateness, execution time, overruns, round trip", _loop, _loop_text),
    "codec": Section("--codec", "the CAN codec's work in one 1 ms period: a command in, the frames due out",
                     _codec, _codec_text),
    "campaign": Section("--campaign", "campaign runs per second at 1 and N workers, the speed-up, and the "
                        "closed-loop real-time factor of one run", _campaign, _campaign_text),
    "flood": Section("--flood", "the fail-safe under receive floods: how long after the last command arrived "
                     "the valves switch off (with -i socketcan -c CHANNEL also under cangen, in its own process)",
                     _flood, _flood_text),
}


def _run(args: argparse.Namespace) -> int:
    chosen = [name for name in SECTIONS if getattr(args, name)] or ["plant"]
    results = {}
    for name in chosen:
        results[name] = SECTIONS[name].run(args)
        if not args.json:
            print(SECTIONS[name].text(results[name]), flush=True)
    if args.json:
        print(json.dumps(results, indent=2))
    return 0


def add_subparser(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="measure the speed of the plant solver (and other parts)",
                                   description=__doc__)
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--plant", action="store_true", help=SECTIONS["plant"].help)
    parser.add_argument("--seconds", type=float, default=600.0, metavar="S",
                        help="simulated length of the real-time factor run (default 600)")
    parser.add_argument("--calls", type=int, default=20_000, metavar="N",
                        help="individually timed 1 ms advances (default 20000)")
    parser.add_argument("--soak", type=float, nargs="?", const=3600.0, default=None, metavar="SECONDS",
                        help=SECTIONS["soak"].help)
    parser.add_argument("--loop", action="store_true", help=SECTIONS["loop"].help)
    parser.add_argument("--codec", action="store_true", help=SECTIONS["codec"].help)
    parser.add_argument("--campaign", action="store_true", help=SECTIONS["campaign"].help)
    parser.add_argument("--campaign-runs", type=int, default=16, metavar="N",
                        help="runs of --campaign at each worker count (default 16)")
    parser.add_argument("--campaign-pairs", type=int, default=3, metavar="N",
                        help="interleaved pairs of --campaign (1 worker, then N) whose median speed-up is given (default 3)")
    parser.add_argument("--jobs", type=int, metavar="N", help="workers of --campaign (default: the CPU count)")
    parser.add_argument("--flood", action="store_true", help=SECTIONS["flood"].help)
    parser.add_argument("--flood-junk", type=int, default=1000, metavar="N",
                        help="unknown frames per period of --flood's virtual-clock run (default 1000)")
    parser.add_argument("--flood-rate", type=float, default=35_000.0, metavar="HZ",
                        help="unknown frames per second of --flood's real-time run (default 35000)")
    parser.add_argument("--loop-seconds", type=float, default=30.0, metavar="S",
                        help="length of each of the two --loop runs (default 30)")
    parser.add_argument("--loop-period", type=_options.period, default=1e-3, metavar="S",
                        help="period of the --loop runs, 0.5-10 ms (default 0.001)")
    _options.add_rt_priority(parser, "run --loop's two runs")
    _options.add_bus(parser, group_title="bus of --loop (default: python-can's virtual bus)")
    live = parser.add_argument_group("live views on --loop's emulator run, to measure what they cost")
    add_live_arguments(live)
    parser.set_defaults(func=_run)
