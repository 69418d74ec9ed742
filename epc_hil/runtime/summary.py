"""Run statistics: timing percentiles in bounded memory, and the final summary."""

import numpy as np


class Histogram:
    """Durations in 1 us bins up to ``span`` s, exact maximum kept aside.

    A run of hours at 1 kHz would hold millions of samples; the bins hold the percentiles to
    1 us at a fixed 400 kB, the last bin collecting everything beyond ``span``. Samples wait in
    a short list and go into the bins a batch at a time: ``add`` runs every period of every
    run, and binning one float at a time through numpy costs more than the list append.
    """

    RESOLUTION = 1e-6
    BATCH = 1024

    def __init__(self, span: float = 0.05):
        self.counts = np.zeros(int(span / self.RESOLUTION) + 1, dtype=np.int64)
        self._last = len(self.counts) - 1
        self._n = 0
        self._max = 0.0
        self._pending: list[float] = []

    def add(self, value: float) -> None:
        self._pending.append(value)
        if len(self._pending) >= self.BATCH:
            self._bin()

    def _bin(self) -> None:
        if not self._pending:
            return
        pending, self._pending = self._pending, []
        values = np.maximum(np.array(pending, dtype=float), 0.0)
        # int() of a non-negative float truncates, as astype does: the bin is the one add() chose before.
        bins = np.minimum((values / self.RESOLUTION).astype(np.int64), self._last)
        found = np.bincount(bins)  # as long as the largest bin: short, for a loop that keeps time
        self.counts[:len(found)] += found
        self._n += len(values)
        self._max = max(self._max, float(values.max()))

    @property
    def n(self) -> int:
        self._bin()
        return self._n

    @property
    def max(self) -> float:
        self._bin()
        return self._max

    def percentile(self, q: float) -> float:
        """The upper edge of the bin holding the q-th percentile (q in %); the maximum past the span."""
        self._bin()
        if self.n == 0:
            return float("nan")
        rank = int(np.ceil(q / 100.0 * self.n))
        b = int(np.searchsorted(np.cumsum(self.counts), max(rank, 1)))
        return self.max if b == self._last else min((b + 1) * self.RESOLUTION, self.max)

    def figures(self) -> dict:
        return {"p50": self.percentile(50), "p99": self.percentile(99), "max": self.max}


def _us(x: float) -> str:
    return f"{x * 1e6:.0f} us"


def format_summary(s: dict) -> str:
    """The final summary of ``Emulator.summary()`` as a few lines of text."""
    lat, exe = s["lateness"], s["execution"]
    lines = [
        f"cycles {s['cycles']}  simulated {s['t']:.3f} s  wall {s['wall']:.3f} s  "
        f"real-time factor {s['rtf']:.3f}  overruns {s['overruns']}",
        f"lateness   p50 {_us(lat['p50'])}  p99 {_us(lat['p99'])}  max {_us(lat['max'])}",
        f"execution  p50 {_us(exe['p50'])}  p99 {_us(exe['p99'])}  max {_us(exe['max'])}",
        "frames in   " + _counts(s["frames_in"]),
        "frames out  " + _counts(s["frames_out"]),
        f"protection errors {s['protection_errors']}  command timeouts {s['command_timeouts']}"
        f"  values clamped on the way out {s.get('clamped_out', 0)}{_by_signal(s.get('clamped_out_by'))}",
        "bus  " + _counts(s["bus"]),
    ]
    if "j1939" in s:
        j = dict(s["j1939"])
        address, transport = j.pop("address"), j.pop("transport")
        where = f"address 0x{address:02X}" if address is not None else "no address"
        lines.append(f"j1939  {where}  {_counts(j)}  transport: {_counts(transport)}")
    if s.get("stopped_by"):
        lines.append(f"stopped: {s['stopped_by']}")
    return "\n".join(lines)


def _by_signal(counts: dict | None) -> str:
    """`` (x_pst 114)``: which plant variables left their signal's range, and how often."""
    return f" ({_counts(counts)})" if counts else ""


def _counts(counts: dict) -> str:
    return "  ".join(f"{k} {v}" for k, v in counts.items() if v) or "none"
