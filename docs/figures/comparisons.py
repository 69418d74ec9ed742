"""The two comparisons with the paper in docs/plant.md: figures and the numbers quoted there.

Run from the repository root: ``.venv/bin/python docs/figures/comparisons.py``.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from epc_hil.plant.cases import CASES  # noqa: E402
from epc_hil.plant.params import load_params  # noqa: E402
from epc_hil.solver.reference import ReferenceStepper  # noqa: E402
from epc_hil.solver.simulate import simulate  # noqa: E402

HERE = Path(__file__).parent
CURVES = {"default curve (model/load_curve.csv)": None,
          "degressive curve (load_curve_degressive.csv)": HERE / "load_curve_degressive.csv"}


def run(params, name):
    case = CASES[name]
    return simulate(ReferenceStepper(params, case.x0), case.profile, case.t_end, 1e-4)


def main():
    traces = {}
    for label, curve in CURVES.items():
        params = load_params(load_curve=curve)
        traces[label] = {name: run(params, name) for name in ("disengage-both", "engage-both")}

    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for (label, runs), colour in zip(traces.items(), ("black", "tab:orange")):
        tr = runs["disengage-both"]
        p = tr.column("p_ch")
        axes[0].plot(tr.t, p / 1e5, color=colour, label=label)
        axes[1].plot(tr.t, tr.column("x_pst") * 1e3, color=colour)
        fill = (tr.t > 0.06) & (tr.t < 0.25)
        rise = np.diff(p)[fill[1:]]
        print(f"disengage-both, {label}: p_ch falls during the fill: {(rise < 0).any()} "
              f"(smallest rise {rise.min() / 1e2:.2f} hPa per 0.1 ms); "
              f"peak {p.max() / 1e5:.3f} bar at {tr.t[p.argmax()]:.4f} s, end {p[-1] / 1e5:.3f} bar")
    axes[0].set_ylabel("p_ch [bar]")
    axes[1].set_ylabel("x_pst [mm]")
    axes[1].set_xlabel("time [s] (load valves open 0.05-0.25 s)")
    axes[0].legend(fontsize=8)
    axes[0].set_title("Disengagement with both load valves: is the pressure monotonic?")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / "comparison-pressure.png", dpi=120)

    fig, ax = plt.subplots(figsize=(7, 4))
    for (label, runs), colour in zip(traces.items(), ("black", "tab:orange")):
        for name, style in (("disengage-both", "-"), ("engage-both", "--")):
            tr = runs[name]
            x = tr.column("x_pst")
            travel = np.abs(x - x[0]) * 1e3
            since = tr.t - 0.05
            ax.plot(since, travel, style, color=colour, label=f"{name}, {label}")
            to_10 = since[np.argmax(travel >= 10.0)] if (travel >= 10.0).any() else float("nan")
            print(f"{name}, {label}: 10 mm of travel after {to_10 * 1e3:.0f} ms, "
                  f"peak speed {np.abs(tr.column('v_pst')).max() * 1e3:.0f} mm/s")
    ax.set_xlim(0, 0.8)
    ax.set_xlabel("time since the valves opened [s]")
    ax.set_ylabel("piston travel [mm]")
    ax.set_title("Engagement (dashed) against disengagement (solid), both valves")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / "comparison-speed.png", dpi=120)


if __name__ == "__main__":
    main()
