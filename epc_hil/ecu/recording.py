"""What the ECU saw and commanded, period by period, and its plot."""

from pathlib import Path

import numpy as np

from epc_hil.files import pyplot
from epc_hil.plant.state import INPUT_NAMES, VALVES

CURRENTS = tuple(f"i_{v}" for v in VALVES)
LABEL_GAP = 0.015  # of the time axis: closer phase changes share the first one's label
COLUMNS = ("t", "x_set", "x_pst", "p_ch") + CURRENTS + INPUT_NAMES


class EcuRecording:
    """Rows of COLUMNS (SI; NaN where a value was not known yet) and the phase changes."""

    def __init__(self):
        self._rows: list[tuple] = []
        self.phases: list[tuple[float, str]] = []
        self.t_offset = 0.0  # s added to every time, so that runs follow each other on one axis

    def add(self, t: float, x_set: float | None, seen: dict[str, float], md: np.ndarray,
            phase: str) -> None:
        nan = float("nan")
        t += self.t_offset
        values = [seen.get(n, nan) for n in ("x_pst", "p_ch") + CURRENTS]
        self._rows.append((t, nan if x_set is None else x_set, *values, *md))
        if not self.phases or self.phases[-1][1] != phase:
            self.phases.append((t, phase))

    def new_run(self, t_offset: float, label: str) -> None:
        """Continue on the same axis from ``t_offset`` with a run named ``label``."""
        self._rows.append((float("nan"),) * len(COLUMNS))  # lines do not join across the gap
        self.t_offset = t_offset
        self.phases.append((t_offset, label))

    def column(self, name: str) -> np.ndarray:
        return np.array([row[COLUMNS.index(name)] for row in self._rows])

    def plot(self, path: str | Path, title: str = "") -> Path:
        """Sensed pressure and position, set-point, duties and currents over time, phases marked;
        a PNG at ``path`` (a ``ConfigError`` without matplotlib, the plot extra)."""
        plt = pyplot()
        t = self.column("t")
        fig, axes = plt.subplots(4, 1, sharex=True, figsize=(11, 9), constrained_layout=True)
        axes[0].plot(t, self.column("p_ch") / 1e5, color="tab:blue")
        # What the ECU was told, after any sensor fault: a shorted sensor plots 0 bar, not the chamber.
        axes[0].set_ylabel("p_ch as sensed [bar]")
        axes[1].plot(t, self.column("x_pst") * 1e3, color="tab:green", label="x_pst as sensed")
        axes[1].plot(t, self.column("x_set") * 1e3, "k--", lw=0.8, label="set-point")
        axes[1].set_ylabel("x_pst as sensed [mm]")
        axes[1].legend(loc="upper right")
        for name in INPUT_NAMES:
            axes[2].step(t, self.column(name) * 100, where="post", label=name)
        axes[2].set_ylabel("duty [%]")
        axes[2].legend(loc="upper right", ncol=4)
        for name in CURRENTS:
            axes[3].plot(t, self.column(name), label=name)
        axes[3].set_ylabel("current [A]")
        axes[3].legend(loc="upper right", ncol=4)
        axes[3].set_xlabel("time [s]")
        labelled = -float("inf")
        for t_phase, phase in self.phases:
            for ax in axes:
                ax.axvline(t_phase, color="red" if phase == "fault" else "0.8", lw=0.7)
            if t_phase - labelled >= LABEL_GAP * (t[-1] - t[0]) or phase == "fault":
                axes[0].annotate(phase, (t_phase, 1.0), xycoords=("data", "axes fraction"),
                                 rotation=90, va="top", fontsize=7)
                labelled = t_phase
        for ax in axes:
            ax.grid(alpha=0.3)
        if title:
            fig.suptitle(title)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path
