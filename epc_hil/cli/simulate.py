"""``epc-hil simulate``: the paper's cases or a profile file, to a CSV trace and a figure.

Several cases go into one figure, overlaid as in the paper's Figs. 4 and 5
(``epc-hil simulate disengage-sl disengage-bl disengage-both --plot fig4.png``).
"""

import argparse

from epc_hil.cli import _options
from epc_hil.cli._options import add_plant_arguments, plant_params, seconds
from epc_hil.errors import ConfigError
from epc_hil.files import check_outputs, pyplot, save_figure
from epc_hil.plant.cases import CASES, INITIAL_STATES
from epc_hil.solver import make_stepper

# Paper colours (Figs. 4, 5): sl red, bl green, se blue, be magenta, both valves black.
_COLOURS = {"disengage-sl": "red", "disengage-bl": "green", "disengage-both": "black",
            "engage-se": "blue", "engage-be": "magenta", "engage-both": "black"}


def add_subparser(subparsers) -> None:
    cases = "\n".join(f"  {c.name:16s} {c.description}, {c.t_end:g} s" for c in CASES.values())
    parser = subparsers.add_parser(
        "simulate", help="simulate the paper's test cases or an input profile",
        description=__doc__, epilog=f"cases:\n{cases}",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("cases", nargs="*", metavar="CASE",
                        help=f"case name(s): {', '.join(CASES)}, or 'all'")
    parser.add_argument("--profile", metavar="FILE", help="input profile (.csv or .toml) instead of a case")
    parser.add_argument("--initial", choices=sorted(INITIAL_STATES),
                        help="initial state for --profile (default: the file's, else engaged)")
    parser.add_argument("--t-end", type=seconds, metavar="S", help="end time for --profile, s")
    parser.add_argument("--dt-out", type=seconds, default=1e-4, metavar="S",
                        help="output interval, s (default 1e-4; also the resolution of the delays)")
    _options.add_solver(parser, default="reference")
    add_plant_arguments(parser)
    parser.add_argument("--out", metavar="FILE", help="CSV trace ({case} is replaced by the case name)")
    parser.add_argument("--plot", metavar="FILE.png", help="figure laid out as the paper's Figs. 4, 5, 8")
    parser.add_argument("--scenario", metavar="FILE",
                        help="a fault scenario instead of a case, on the virtual clock (docs/scenarios.md); "
                             "--out then traces the plant every --dt-out")
    _options.add_reports(parser)
    parser.set_defaults(func=_run)


def _run(args) -> int:
    from epc_hil.solver.simulate import simulate
    from epc_hil.trace import valve_delays

    if not args.scenario:
        for option in ("json", "junit"):
            if getattr(args, option):
                raise ConfigError(f"--{option} writes a scenario's verdicts: give --scenario FILE")
    if args.plot:
        pyplot()  # before the run: a missing extra is said at once
    params = plant_params(args)
    inputs = {"--params": args.params, "--load-curve": args.load_curve, "--profile": args.profile,
              "--scenario": args.scenario}
    if args.scenario:
        check_outputs(inputs, {"--out": args.out, "--json": args.json, "--junit": args.junit})
        return _scenario(args, params)
    runs = _runs(args)
    if args.out and len(runs) > 1 and "{case}" not in args.out:
        raise ConfigError("--out: several cases need '{case}' in the file name")
    outs = {f"--out ({name})": args.out.replace("{case}", name) for name, *_ in runs} if args.out else {}
    check_outputs(inputs, {**outs, "--plot": args.plot})
    results = []
    for name, profile, x0, t_end in runs:
        trace = simulate(make_stepper(args.solver, params, x0), profile, t_end, args.dt_out)
        results.append((name, trace))
        if args.out:
            trace.write_csv(args.out.replace("{case}", name))
        print(_summary(name, trace, valve_delays(trace, profile, *_strokes(params))))
    if args.plot:
        _plot(results, args.plot)
    return 0


def _scenario(args, params) -> int:
    from epc_hil.scenarios.runner import run_files

    if args.cases or args.profile:
        raise ConfigError("give case names, --profile or --scenario, not several")
    trace = (args.out, args.dt_out, "--out") if args.out else None
    outcomes = run_files([args.scenario], params, args.solver, json_path=args.json, junit_path=args.junit,
                         trace=trace)
    return 0 if all(o.passed for o in outcomes) else 1


def _strokes(params):
    from epc_hil.plant import params as P

    return ([params.p[P.valve_index(k, field)] for k in range(4)] for field in (P.X_LIM1, P.X_LIM2))


def _runs(args):
    """(name, profile, x0, t_end) for each case asked for."""
    from epc_hil.solver.simulate import read_profile

    if args.profile:
        if args.cases:
            raise ConfigError("give either case names or --profile, not both")
        pf = read_profile(args.profile)
        initial = args.initial or pf.initial or "engaged"
        if initial not in INITIAL_STATES:
            raise ConfigError(f"{args.profile}: initial must be one of {', '.join(INITIAL_STATES)}")
        t_end = args.t_end or pf.t_end or float(pf.profile.t[-1]) + 0.5
        return [(args.profile, pf.profile, INITIAL_STATES[initial], t_end)]
    names = list(CASES) if args.cases == ["all"] else args.cases
    if not names:
        raise ConfigError("name a case (or 'all') or give --profile FILE")
    unknown = [n for n in names if n not in CASES]
    if unknown:
        raise ConfigError(f"unknown case(s) {', '.join(unknown)}; the cases are {', '.join(CASES)}")
    return [(n, CASES[n].profile, CASES[n].x0, CASES[n].t_end) for n in names]


def _summary(name, trace, delays) -> str:
    def ms(kind):
        items = [f"{v} {d * 1e3:.1f} ms" if d is not None else f"{v} never" for v, d in delays[kind].items()
                 if d is not None or kind == "open"]
        return f"{kind} " + (" ".join(items) if items else "-")

    p_peak = trace.column("p_ch").max()
    x_end = trace.column("x_pst")[-1]
    return (f"{name}: {ms('open')}; {ms('close')}; peak p_ch {p_peak / 1e5:.3f} bar; "
            f"final x_pst {x_end * 1e3:.2f} mm at {trace.t[-1]:.3f} s")


def _plot(results, path) -> None:
    plt = pyplot()

    from epc_hil.plant.state import VALVES

    # Left column the valves (Fig. 4/5 left), right column the chamber and piston (right).
    panels = (("u_term_{v}", "u_term [V]", 1.0), ("i_{v}", "i [A]", 1.0), ("x_{v}", "x [mm]", 1e3),
              ("r_{v}", "r [g/s]", 1e3), ("p_ch", "p_ch [bar]", 1e-5), ("x_pst", "x_pst [mm]", 1e3))
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for n, (name, trace) in enumerate(results):
        colour = _COLOURS.get(name, f"C{n}")
        for ax, (column, label, scale) in zip(axes.T.flat, panels):
            label_case = name
            for valve in VALVES if "{v}" in column else ("sl",):
                y = trace.column(column.format(v=valve))
                if "{v}" in column and not abs(y).max() > 0.0:
                    continue  # an undriven valve: leave its flat line out
                style = "--" if "{v}" in column and valve in ("bl", "be") else "-"
                ax.plot(trace.t, y * scale, style, color=colour, lw=1, label=label_case)
                label_case = None
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes[0, 1].legend(fontsize=8)
    axes[0, 0].set_title("valves (solid: small, dashed: big)")
    axes[0, 1].set_title("chamber and piston")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
