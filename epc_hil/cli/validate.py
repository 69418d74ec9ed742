"""``epc-hil validate``: the real-time solver against the reference on the paper's cases.

The table has the layout of the paper's Table 9: per case, the eq. (83)-(84) error of
each of the six outputs and the partial error (85), then the total (86), here in percent
of the real-time solver against the tight-tolerance reference, with each solver's run
time beside it. Exits 1 if a case's partial error exceeds the limit.
"""

import argparse
import json
import time

from epc_hil.cli import _options
from epc_hil.plant.cases import CASES
from epc_hil.plant.state import OUTPUT_NAMES

LIMIT = 0.005  # partial error per case, 0.5 %


def _timed_run(stepper, case, dt):
    from epc_hil.solver.simulate import simulate

    start = time.perf_counter()
    trace = simulate(stepper, case.profile, case.t_end, dt)
    return trace, time.perf_counter() - start


def validate(names=None, period: float = 1e-3, rtol: float = 1e-8, references=None) -> dict:
    """Errors of RealTimeStepper against ReferenceStepper on the named cases (default all).

    ``references`` may map case names to reference traces already computed (with their run
    time) as ``{name: (trace, seconds)}``; the ones missing are computed and added to it.
    """
    # Imported here: every epc-hil command loads this module, few need scipy and numba.
    from epc_hil.plant.params import load_params
    from epc_hil.solver.realtime import RealTimeStepper
    from epc_hil.solver.reference import ReferenceStepper
    from epc_hil.trace import error_measure, total

    params = load_params()
    references = {} if references is None else references
    rows = {}
    for name in names or CASES:
        case = CASES[name]
        if name not in references:
            references[name] = _timed_run(ReferenceStepper(params, case.x0, rtol=rtol), case, period)
        ref, ref_seconds = references[name]
        test, rt_seconds = _timed_run(RealTimeStepper(params, case.x0), case, period)
        e = error_measure(ref, test)
        rows[name] = {"errors": dict(e.e), "partial": e.partial,
                      "reference_seconds": ref_seconds, "realtime_seconds": rt_seconds,
                      "simulated_seconds": case.t_end}
    worst = max(r["partial"] for r in rows.values())
    return {"period": period, "rtol": rtol, "limit": LIMIT, "cases": rows,
            "total": total([r["partial"] for r in rows.values()]), "worst_partial": worst,
            "passed": worst <= LIMIT}


ERROR_HEAD = "".join(f"{n:>8s}" for n in OUTPUT_NAMES) + f"{'partial':>9s}"


def error_columns(errors: dict, partial: float) -> str:
    """One row's errors of the six outputs and its partial error in percent, Table 9's columns
    ("-" for an output not measured)."""
    return ("".join(f"{100 * errors[n]:8.3f}" if n in errors else f"{'-':>8s}" for n in OUTPUT_NAMES)
            + f"{100 * partial:9.3f}")


def table(result: dict) -> str:
    """The result laid out as the paper's Table 9 (errors in percent), run times beside it."""
    head = f"{'k':>2}  {'test case':16s}{ERROR_HEAD}   {'reference':>10s} {'real-time':>10s}"
    lines = [f"Errors (%) of the real-time solver against the reference (Radau, rtol "
             f"{result['rtol']:g}), eqs. (83)-(86), outputs every {result['period'] * 1e3:g} ms",
             head, "-" * len(head)]
    for k, (name, r) in enumerate(result["cases"].items(), start=1):
        lines.append(f"{k:2d}  {name:16s}{error_columns(r['errors'], r['partial'])}   "
                     f"{r['reference_seconds']:9.2f}s {r['realtime_seconds']:9.3f}s")
    lines.append("-" * len(head))
    lines.append(f"{'total':18s}" + " " * 8 * len(OUTPUT_NAMES) + f"{100 * result['total']:9.3f}")
    verdict = "met" if result["passed"] else "EXCEEDED"
    lines.append(f"limit {100 * result['limit']:g} % partial per case: {verdict} "
                 f"(worst {100 * result['worst_partial']:.3f} %)")
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    result = validate(args.case, period=args.period, rtol=args.rtol)
    print(json.dumps(result, indent=2) if args.json else table(result))
    return 0 if result["passed"] else 1


def add_subparser(subparsers) -> None:
    parser = subparsers.add_parser("validate", help="hold the real-time solver against the reference "
                                   "on the paper's cases (Table 9 layout)", description=__doc__)
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--case", action="append", choices=list(CASES), metavar="NAME",
                        help=f"run only this case (repeatable; default all: {', '.join(CASES)})")
    parser.add_argument("--period", type=_options.period, default=1e-3, metavar="S",
                        help="I/O period of the real-time solver and output interval, 0.5-10 ms (default 0.001)")
    parser.add_argument("--rtol", type=float, default=1e-8,
                        help="the reference's relative tolerance (default 1e-8)")
    parser.set_defaults(func=_run)
