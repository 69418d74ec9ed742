"""The loop's side of the bus: send, drain without blocking, and outlive the bus going away.

An interface taken down or an adapter pulled out must not stop the plant: the link closes the
bus, reports it, drops what would have been sent (nothing queues up while the bus is gone) and
reopens it with a doubling back-off. Error frames and bus-off are counted and reported.
"""

from collections.abc import Callable

import can

CAN_ERR_BUSOFF = 0x40  # error class bit of a SocketCAN error frame (linux/can/error.h)

Report = Callable[[float, str], None]


class BusLink:
    """A python-can bus opened by ``open_bus`` and reopened by it after a failure.

    A failing send drops that frame only (a full transmit queue passes); sends failing for
    ``down_after`` s on end, or a failing receive, mean the bus is gone.
    """

    def __init__(
        self,
        open_bus: Callable[[], can.BusABC],
        report: Report,
        backoff: tuple[float, float] = (0.1, 5.0),
        down_after: float = 0.1,
        max_drain: int = 256,
    ):
        self._open_bus, self._report = open_bus, report
        self._backoff_min, self._backoff_max = backoff
        self._down_after, self._max_drain = down_after, max_drain
        self.counts = dict.fromkeys(
            ("error_frames", "bus_off", "send_errors", "recv_errors", "dropped_while_down",
             "disconnects", "reconnects"), 0)
        self.bus: can.BusABC | None = open_bus()
        self._failing_since: float | None = None
        self._backoff = self._backoff_min
        self._retry_at = 0.0

    @property
    def up(self) -> bool:
        return self.bus is not None

    def drain(self, t: float) -> list[can.Message]:
        """The frames waiting now, at most ``max_drain``, error frames counted and left out."""
        if self.bus is None:
            self._reconnect(t)
            return []
        frames = []
        try:
            for _ in range(self._max_drain):
                msg = self.bus.recv(timeout=0)
                if msg is None:
                    break
                if msg.is_error_frame:
                    self._error_frame(t, msg)
                else:
                    frames.append(msg)
        except (can.CanError, OSError) as exc:
            self.counts["recv_errors"] += 1
            self._lose(t, f"receive failed: {exc}")
        return frames

    def send(self, t: float, msg: can.Message) -> bool:
        """Send ``msg``; False if it was dropped."""
        if self.bus is None:
            self.counts["dropped_while_down"] += 1
            return False
        try:
            self.bus.send(msg, timeout=0)
        except (can.CanError, OSError) as exc:
            self.counts["send_errors"] += 1
            if self._failing_since is None:
                self._failing_since = t
            elif t - self._failing_since >= self._down_after:
                self._lose(t, f"send failing for {t - self._failing_since:.3f} s: {exc}")
            return False
        self._failing_since = None
        # Only a bus that carries frames again has recovered: an interface that is still down
        # may open fine and fail on the first send, and must not be retried ever faster.
        self._backoff = self._backoff_min
        return True

    def close(self) -> None:
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None

    def _error_frame(self, t: float, msg: can.Message) -> None:
        self.counts["error_frames"] += 1
        if msg.arbitration_id & CAN_ERR_BUSOFF:
            self.counts["bus_off"] += 1
            self._report(t, "bus-off reported by the controller")

    def _lose(self, t: float, why: str) -> None:
        self.counts["disconnects"] += 1
        self._report(t, f"bus lost ({why}); the plant keeps running, retrying in {self._backoff:.1f} s")
        try:
            self.bus.shutdown()
        except (can.CanError, OSError):
            pass  # the adapter is already gone; nothing left to release
        self.bus = None
        self._failing_since = None
        self._retry_later(t)

    def _retry_later(self, t: float) -> None:
        self._retry_at = t + self._backoff
        self._backoff = min(2 * self._backoff, self._backoff_max)

    def _reconnect(self, t: float) -> None:
        if t < self._retry_at:
            return
        try:
            self.bus = self._open_bus()
        except (can.CanError, OSError, ValueError) as exc:
            self._report(t, f"bus still unavailable ({exc}); next try in {self._backoff:.1f} s")
            self._retry_later(t)
            return
        self.counts["reconnects"] += 1
        self._report(t, "bus back")
