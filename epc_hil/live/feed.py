"""The hand-over from the loop's thread to the web page's: a bounded window of snapshots.

The loop appends (one ``deque.append``, which never blocks and drops the oldest once the
window is full); the server copies the window (``deque.copy``, one step under the
interpreter lock, so it never sees a half-done append) and picks what is newer than what the
page has. Neither side waits for the other.
"""

from collections import deque
from collections.abc import Callable

from epc_hil.live.snapshot import snapshot

DEFAULT_RATE = 50.0  # snapshots per second of the loop's clock
WINDOW = 30.0  # s of snapshots kept for a page that (re)connects


class Feed:
    """An observer of the period loop (``observers``) keeping the last ``WINDOW`` s of
    snapshots; ``extra()``, if given, adds entries (the demo's ECU adds its set-point)."""

    def __init__(self, rate: float = DEFAULT_RATE, extra: Callable[[], dict] | None = None):
        self.interval, self.extra = 1.0 / rate, extra
        self._window: deque[dict] = deque(maxlen=int(rate * WINDOW))
        self._seq = 0
        self._next = 0.0

    def __call__(self, loop) -> None:
        now = loop.clock.now()
        if now + 1e-9 < self._next:
            return
        self._next = now + self.interval
        snap = snapshot(loop)
        if self.extra is not None:
            snap.update(self.extra())
        self._seq += 1
        snap["seq"] = self._seq
        self._window.append(snap)

    def since(self, seq: int) -> list[dict]:
        """The snapshots newer than ``seq``, oldest first."""
        return [s for s in self._window.copy() if s["seq"] > seq]

    @property
    def latest(self) -> dict | None:
        window = self._window.copy()
        return window[-1] if window else None
