"""The clocks that pace the period loop.

Both hand out deadlines on a fixed grid of one period. ``RealTimeClock`` waits for them on
the monotonic clock; ``VirtualClock`` jumps to them, so that a run depends on its inputs only.
Both map the receive time stamps of frames (wall-clock seconds since the epoch, as python-can
gives them) onto their own time (``arrival``).
"""

import bisect
import os
import time
from collections.abc import Callable

from epc_hil.errors import ConfigError

_perf = time.perf_counter
# s: the loop periods the real-time solver is validated at (docs/solver.md); a period outside
# costs unbounded work in one compiled call (1e6 s) or does no substeps at all (1e299 s).
PERIOD_RANGE = (0.5e-3, 10e-3)


def use_fifo_scheduling(priority: int) -> None:
    """Run the calling thread (and the threads it starts later) under SCHED_FIFO at ``priority``.

    On a loaded machine an ordinary process is preempted for whole scheduler slices, which the
    loop sees as overruns; a real-time policy lets it preempt ordinary work instead. Its sleeps
    still give the processor back every period, and the kernel's real-time throttling keeps a
    runaway from locking the machine.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except AttributeError:
        raise ConfigError("--rt-priority: this system has no SCHED_FIFO scheduling") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--rt-priority {priority}: cannot switch to SCHED_FIFO: {exc} "
                          "(needs root or CAP_SYS_NICE, and 1..99)") from None


class RealTimeClock:
    """Deadlines on the monotonic clock, reached by sleeping and then spinning the last part.

    ``time.sleep`` wakes up late by a scheduler tick on a loaded machine, so it is asked to wake
    ``spin`` seconds early and the rest is spent reading the clock. A period whose work ends past
    the next deadline is an overrun; the grid then moves on to the first deadline still ahead
    instead of running the missed periods back to back.
    """

    realtime = True

    def __init__(self, period: float, spin: float = 200e-6):
        self.period, self.spin = period, spin
        self.overruns = 0
        self.skipped = 0  # periods dropped from the grid by resynchronising
        self.start()

    def start(self) -> None:
        self.epoch = time.time()
        self._t0 = _perf()
        # The current deadline, s since ``start``: the nominal time of the period's boundary.
        # An attribute, not a property: the loop reads it every period.
        self.deadline = 0.0

    def now(self) -> float:
        """Seconds since ``start``."""
        return _perf() - self._t0

    def arrival(self) -> Callable[[float], float]:
        """Maps a wall-clock time stamp of the last moments onto this clock. The offset is read
        now, once for a whole drain: what counts is a frame's age, so a step of the wall clock
        since ``start`` (NTP) does not shift it, and the epoch of ``start`` plays no part."""
        offset = self.now() - time.time()
        return lambda stamp: stamp + offset

    def wait(self) -> float:
        """Block until the current deadline; the lateness of the wake-up in s."""
        target = self._t0 + self.deadline
        rest = target - _perf() - self.spin
        if rest > 0:
            time.sleep(rest)
        while (now := _perf()) < target:
            pass
        return now - target

    def done(self) -> bool:
        """Close the period's work: move to the next deadline; True if it was an overrun."""
        self.deadline += self.period
        late = self.now() - self.deadline
        if late <= 0:
            return False
        self.overruns += 1
        missed = int(late // self.period) + 1
        self.skipped += missed
        self.deadline += missed * self.period
        return True


class VirtualClock:
    """Simulated time as the clock: each deadline is reached at once, nothing is ever late.

    ``now`` is the deadline itself, so that everything the loop derives from the clock (frame
    time stamps, the status frame's real-time factor of 1) is the same on every run.
    """

    realtime = False
    overruns = 0
    skipped = 0
    HISTORY = 4096  # periods whose wall-clock times are kept for ``arrival``

    def __init__(self, period: float):
        self.period = period
        self.start()

    def start(self) -> None:
        self.epoch = 0.0
        self._k = 0
        self.deadline = 0.0  # k periods: kept as the product, not summed, so that it does not drift
        self._walls: list[float] = []  # wall-clock time of reaching deadline k0, k0 + 1, ...
        self._k0 = 0

    def now(self) -> float:
        return self.deadline

    def wait(self) -> float:
        if len(self._walls) == 2 * self.HISTORY:
            del self._walls[:self.HISTORY]
            self._k0 += self.HISTORY
        self._walls.append(time.time())
        return 0.0

    def arrival(self) -> Callable[[float], float]:
        """Maps a wall-clock time stamp onto simulated time: a frame stamped between reaching
        two deadlines arrived during the period that ends at the later one, where the loop
        drains it when it keeps up. Older than the history: its first deadline."""
        return self._arrival  # the history changes only in ``wait``: the same map all period

    def _arrival(self, stamp: float) -> float:
        return (self._k0 + bisect.bisect_right(self._walls, stamp)) * self.period

    def done(self) -> bool:
        self._k += 1
        self.deadline = self._k * self.period
        return False

