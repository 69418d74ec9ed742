"""The clutch characteristic and the two comparisons with the paper in docs/plant.md: figures
and the numbers quoted there.

Run from the repository root: ``.venv/bin/python docs/figures/comparisons.py``.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from epc_hil.paths import MODEL_DIR  # noqa: E402
from epc_hil.plant import clutch  # noqa: E402
from epc_hil.plant.cases import CASES  # noqa: E402
from epc_hil.plant.params import load_params  # noqa: E402
from epc_hil.solver.reference import ReferenceStepper  # noqa: E402
from epc_hil.solver.simulate import simulate  # noqa: E402

HERE = Path(__file__).parent
CURVES = {"the clutch's springs (model/clutch.toml)": MODEL_DIR / "clutch.toml",
          "linear alternative (model/load_curve.csv)": MODEL_DIR / "load_curve.csv"}


def characteristic_figure(params):
    """The default load curve, the springs it is made of, and the two rest states' bands."""
    c = clutch.read_clutch(MODEL_DIR / "clutch.toml")
    z = np.linspace(0.0, 8e-3, 4001)
    parts = clutch.components(c, z)
    keep = parts["x"] <= c["x_span"]
    x = parts["x"][keep] * 1e3
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(x, parts["F"][keep] / 1e3, color="black", lw=2, label="release load F_load (clutch.toml)")
    ax.plot(x, parts["diaphragm"][keep] / 1e3, "--", label="diaphragm spring / i (Almen-László)")
    ax.plot(x, parts["cushion"][keep] / 1e3, "--", label="cushion spring / i")
    ax.plot(x, parts["leaf"][keep] / 1e3, "--", label="leaf springs / i")
    linear = load_params(load_curve=CURVES["linear alternative (model/load_curve.csv)"])
    ax.plot(linear.load_x * 1e3, linear.load_F / 1e3, ":", color="grey", label="linear alternative")
    v = params.values
    for x_mm, gauge, tag in ((0.0, 0.0, "(80)"), (15.43, 3e5, "(82)")):
        push = gauge * v["A_pst"] + v["c_hsp"] * (v["x_hsp0"] - x_mm * 1e-3)
        band = v["mu_pst"] * gauge * v["A_pst"]
        ax.errorbar([x_mm], [push / 1e3], yerr=[[band / 1e3], [band / 1e3]], fmt="o", color="tab:red", capsize=4)
        ax.annotate(f"rest {tag}", (x_mm, push / 1e3), textcoords="offset points", xytext=(6, -14), color="tab:red")
    ax.set_xlabel("piston (bearing) travel x_pst [mm]")
    ax.set_ylabel("force at the bearing [kN]")
    ax.set_ylim(0, 10)
    ax.set_xlim(0, 22)
    ax.set_title(f"Clutch characteristic: lever ratio i = {parts['i']:.1f}, clamp load {parts['F_clamp'] / 1e3:.1f} kN")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / "load_curve.png", dpi=120)
    F = params.load_F
    print(f"load curve: {F[0]:.0f} N at 0 mm, maximum {F.max():.0f} N at {params.load_x[F.argmax()] * 1e3:.1f} mm, "
          f"{np.interp(0.01543, params.load_x, F):.0f} N at 15.43 mm, {np.interp(0.022, params.load_x, F):.0f} N at 22 mm; "
          f"clamp load {parts['F_clamp']:.0f} N")


def run(params, name):
    case = CASES[name]
    return simulate(ReferenceStepper(params, case.x0), case.profile, case.t_end, 1e-4)


def main():
    characteristic_figure(load_params(load_curve=MODEL_DIR / "clutch.toml"))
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
        q = p[fill]
        fall = np.max(np.maximum.accumulate(q) - q)
        print(f"disengage-both, {label}: largest fall of p_ch during the fill {fall:.0f} Pa; "
              f"peak {p.max() / 1e5:.3f} bar at {tr.t[p.argmax()]:.4f} s, end {p[-1] / 1e5:.3f} bar")
    for label, runs in traces.items():
        tr = runs["engage-both"]
        q = tr.column("p_ch")[(tr.t > 0.06) & (tr.t < 0.85)]
        print(f"engage-both, {label}: largest rise of p_ch while venting {np.max(q - np.minimum.accumulate(q)):.0f} Pa")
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
