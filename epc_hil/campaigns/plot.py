"""``--plot``: per scenario, the robustness map (pass and fail, and the margin of its most
critical expectation, over two varied keys) beside the distributions of its key figures."""

import numpy as np

from epc_hil.campaigns.execute import RunResult
from epc_hil.campaigns.format import Campaign
from epc_hil.campaigns.report import tally
from epc_hil.errors import ConfigError
from epc_hil.files import pyplot, save_figure


def check_axes(campaign: Campaign, text: str | None) -> tuple[str, str | None]:
    """The map's two keys (the second None when one key varies), checked before anything runs."""
    pyplot()
    keys = [v.key for v in campaign.variables]
    axes = text.split(",") if text else keys[:2]
    if not axes:
        raise ConfigError(f"--plot: {campaign.path} varies nothing to map")
    if len(axes) > 2 or any(a not in keys for a in axes):
        raise ConfigError(f"--plot-axes {text}: give one or two of the varied keys ({', '.join(keys)})")
    return axes[0], axes[1] if len(axes) == 2 else None


def _critical(t) -> str:
    """The expectation of a scenario that failed most often, else the one first in the file."""
    return max(t.expectations.values(), key=lambda e: e.failed).name


def plot(campaign: Campaign, results: list[RunResult], axes: tuple[str, str | None], path) -> None:
    plt = pyplot()
    tallies = [t for t in tally(results).values() if t.expectations]
    x_key, y_key = axes
    fig, grid = plt.subplots(len(tallies) or 1, 2, figsize=(12, 3.6 * max(1, len(tallies))), squeeze=False)
    for row, t in zip(grid, tallies):
        runs = [r for r in results if r.scenario == t.name and r.status != "error"]
        critical = _critical(t)
        x = np.array([r.values[x_key] for r in runs], dtype=float)
        y = np.array([r.values[y_key] if y_key else 0.0 for r in runs], dtype=float)
        margin = np.array([next((v["margin"] for v in r.verdicts if v["name"] == critical), None) or np.nan
                           for r in runs], dtype=float)
        ok = np.array([r.passed for r in runs], dtype=bool)
        ax = row[0]
        dots = ax.scatter(x[ok], y[ok], c=margin[ok], cmap="viridis", marker="o", s=28, label="passed")
        ax.scatter(x[~ok], y[~ok], color="tab:red", marker="x", s=40, label="failed")
        if ok.any():
            fig.colorbar(dots, ax=ax, label="margin")
        ax.set_xlabel(x_key)
        ax.set_ylabel(y_key or "")
        ax.set_title(f"{t.name}: {t.passed} of {t.runs} passed\nmargin of: {critical}", fontsize=9)
        ax.legend(fontsize=8, loc="best")
        ax = row[1]
        names = sorted({k for r in runs for k in r.figures})
        for name in names:
            ax.hist([r.figures[name] * 1e3 for r in runs if name in r.figures], bins=20, alpha=0.6, label=name)
        if names:
            ax.set_xlabel("time from the window's opening to the condition, ms")
            ax.set_ylabel("runs")
            ax.legend(fontsize=7, loc="best")
        else:
            ax.hist(margin[np.isfinite(margin)], bins=20, color="tab:gray")
            ax.set_xlabel(f"margin of: {critical}")
        ax.set_title(f"{t.name}: distributions", fontsize=9)
    fig.suptitle(f"campaign {campaign.name} ({len(results)} runs)")
    fig.tight_layout()
    save_figure(fig, path)
