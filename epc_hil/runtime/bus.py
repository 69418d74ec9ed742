"""The loop's side of the bus: send, drain without blocking, and outlive the bus going away.

An interface taken down or an adapter pulled out must not stop the plant: the link closes the
bus, reports it, drops what would have been sent (nothing queues up while the bus is gone) and
reopens it with a doubling back-off. Error frames and bus-off are counted and reported.

Every frame drained carries its arrival on the loop's clock, from the receive time stamp the
interface gave it (on SocketCAN the kernel's), so that the command timeout counts from when a
command arrived, not from when a backlog let the loop read it. Frames lost before they could be
read, in the kernel's socket queue or in the interface, are counted too.
"""

import argparse
import importlib
import inspect
import itertools
import math
import socket
import struct
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can
import can.cli

from epc_hil.errors import ConfigError

CAN_ERR_BUSOFF = 0x40  # error class bit of a SocketCAN error frame (linux/can/error.h)
REPORT_EVERY = 1.0  # s: at most one line per kind of repeated event (bus-off floods)
# getsockopt(SOL_SOCKET, SO_MEMINFO) gives the socket's u32 counters; SK_MEMINFO_DROPS is the one
# SO_RXQ_OVFL would report per frame (linux/sock_diag.h). SO_RXQ_OVFL itself would add a second
# ancillary item to every receive, which python-can's socketcan receive refuses.
SO_MEMINFO, SK_MEMINFO_DROPS, SK_MEMINFO_VARS = 55, 8, 9
# Interface counters of frames the driver or controller could not pass on (Linux sysfs).
INTERFACE_DROPS = ("rx_dropped", "rx_over_errors", "rx_fifo_errors")
LOST_EVERY = 0.1  # s between readings of those counters: each reading is a system call
_LOOK_EVERY = 16  # frames read between two looks at the clock (a system call under UML)

Report = Callable[[float, str], None]
BusOpener = Callable[[], can.BusABC]

_NO_BUS = ("no CAN bus configured: give -i/--interface and -c/--channel (e.g. -i socketcan -c vcan0, "
           "or -i virtual), or set them in a python-can configuration file or the CAN_INTERFACE "
           "and CAN_CHANNEL environment variables")
_private = itertools.count()


def bus_opener(options: argparse.Namespace | dict | None = None, default: dict | None = None) -> BusOpener:
    """A function opening the bus that python-can ``options`` describe: the namespace of
    ``can.cli.add_bus_arguments`` (-i/-c/-b/--bus-kwargs), or keyword arguments of
    ``can.Bus``. What they leave unset comes from ``default`` if given (both interface and
    channel unset), else from python-can's configuration file and environment."""
    if options is None or isinstance(options, dict):
        kwargs = {**(default or {}), **(options or {})}
        return lambda: can.Bus(**kwargs)
    if default is not None and "interface" not in options and "channel" not in options:
        options = argparse.Namespace(**{**vars(options), **default})
    _warn_unnamed_bus_kwargs(options)

    def from_options() -> can.BusABC:
        try:
            return can.cli.create_bus_from_namespace(options)
        except argparse.ArgumentError as exc:
            raise exc.__cause__ from None  # python-can's own reason, not its argparse wrapper
    return from_options


def _warn_unnamed_bus_kwargs(namespace: argparse.Namespace) -> None:
    """Say which ``--bus-kwargs`` the interface names no parameter for: python-can passes them
    on to interfaces that read extra keywords (pcan's FD timing), and drops them silently in
    the others (``virtual``, ``socketcan``), so a misspelt one would go unnoticed."""
    kwargs, interface = getattr(namespace, "bus_kwargs", None) or {}, getattr(namespace, "interface", None)
    if not kwargs or interface not in can.interfaces.BACKENDS:
        return
    module, name = can.interfaces.BACKENDS[interface]
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return  # the bus opener says why it cannot be used
    named = set(inspect.signature(cls.__init__).parameters) | set(inspect.signature(can.BusABC.__init__).parameters)
    for key in sorted(set(kwargs) - named):
        print(f"epc-hil: warning: --bus-kwargs {key}: the {interface} interface names no such "
              "parameter and may ignore it", file=sys.stderr)


def private_channel(prefix: str = "epc-hil") -> str:
    """A python-can ``virtual`` channel name no other emulator in this process uses."""
    return f"{prefix}-{next(_private)}"


def open_bus(opener: BusOpener) -> can.BusABC:
    """``opener()``; a bus that cannot be opened at the start is the user's configuration: one
    line. (The reference ECU opens its bus so, once; ``BusLink`` so on its first open.)"""
    try:
        return opener()
    except can.CanInterfaceNotImplementedError as exc:
        raise ConfigError(f"{_NO_BUS} ({exc})") from None
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise ConfigError(f"cannot open the CAN bus: {exc}") from None
Arrival = Callable[[float], float]  # a receive time stamp (s since the epoch) -> the loop's clock


class BusLink:
    """A python-can bus opened by ``opener`` and reopened by it after a failure.

    A failing send drops that frame only (a full transmit queue passes); sends failing for
    ``down_after`` s on end, or a failing receive, mean the bus is gone.
    """

    def __init__(
        self,
        opener: BusOpener,
        report: Report,
        backoff: tuple[float, float] = (0.1, 5.0),
        down_after: float = 0.1,
        max_drain: int = 256,
    ):
        self._open_bus, self._report = opener, report
        self._backoff_min, self._backoff_max = backoff
        self._down_after, self._max_drain = down_after, max_drain
        self.counts = dict.fromkeys(
            ("error_frames", "bus_off", "send_errors", "recv_errors", "dropped_while_down",
             "disconnects", "reconnects", "rx_queue_overflow", "rx_interface_dropped", "untimed"), 0)
        self._failing_since: float | None = None
        self._backoff = self._backoff_min
        self._retry_at = 0.0
        self._quiet_until: dict[str, float] = {}  # report key -> end of its quiet second
        self._unreported: dict[str, int] = {}
        self._lost_at = -math.inf
        self.bus: can.BusABC | None = None
        self._opened(open_bus(opener))  # failing now: the configuration

    @property
    def up(self) -> bool:
        return self.bus is not None

    @property
    def lost(self) -> int:
        """Frames lost before the loop could read them: socket queue overflows and interface drops."""
        return self.counts["rx_queue_overflow"] + self.counts["rx_interface_dropped"]

    def drain(self, t: float, arrival: Arrival | None = None,
              until: float | None = None) -> list[tuple[can.Message, float]]:
        """The frames waiting now, each with its arrival on the loop's clock; error frames are
        counted and left out. At most ``max_drain``, and no more once ``time.perf_counter()``
        has passed ``until``: the rest waits for the next period.

        ``arrival`` maps a frame's receive time stamp onto the loop's clock. Without it every
        arrival is ``t``; with it, so is that of a frame without a usable stamp (none, or one
        from before the bus was opened: another clock), counted as ``untimed``. No arrival is
        later than ``t``.
        """
        if self.bus is None:
            self._reconnect(t)
            return []
        if t - self._lost_at >= LOST_EVERY:
            self._count_lost(t)
        frames = []
        try:
            # The queue is empty in most periods: then one receive is all, with no loop set up.
            msg = self.bus.recv(timeout=0)
            n = 1  # receives so far
            while msg is not None:
                if msg.is_error_frame:
                    self._error_frame(t, msg)
                elif arrival is None or not msg.timestamp >= self._opened_wall:
                    self.counts["untimed"] += arrival is not None
                    frames.append((msg, t))
                else:
                    frames.append((msg, min(arrival(msg.timestamp), t)))
                if n == self._max_drain:
                    break
                n += 1
                if until is not None and n % _LOOK_EVERY == 0 and time.perf_counter() > until:
                    break
                msg = self.bus.recv(timeout=0)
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
            self._count_lost(math.inf)
            self.bus.shutdown()
            self.bus = None

    def _opened(self, bus: can.BusABC) -> None:
        """Take a freshly opened bus: its loss counters start from their present values."""
        self.bus = bus
        # No frame can have reached the bus before it was opened (a second's slack between
        # clocks): a stamp from before is on another clock, not a frame from long ago.
        self._opened_wall = time.time() - 1.0
        self._sock = _can_socket(bus)
        self._stats = Path("/sys/class/net", bus.channel, "statistics") if self._sock is not None else None
        self._lost_seen = self._read_lost()

    def _read_lost(self) -> tuple[int, int]:
        """(socket queue drops, interface drops) as the kernel counts them now; 0 where unknown."""
        queue = 0
        if self._sock is not None:
            try:
                info = self._sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * SK_MEMINFO_VARS)
                queue = struct.unpack_from(f"{SK_MEMINFO_VARS}I", info)[SK_MEMINFO_DROPS]
            except (OSError, struct.error):
                self._sock = None  # a kernel without SO_MEMINFO: not asked again
        interface = 0
        for name in INTERFACE_DROPS if self._stats is not None else ():
            try:
                interface += int((self._stats / name).read_text())
            except (OSError, ValueError):
                pass  # not every driver keeps every counter
        return queue, interface

    def _count_lost(self, t: float) -> None:
        self._lost_at = t
        now = self._read_lost()
        for key, before, after in zip(("rx_queue_overflow", "rx_interface_dropped"), self._lost_seen, now):
            self.counts[key] += max(after - before, 0)
        self._lost_seen = now

    def _error_frame(self, t: float, msg: can.Message) -> None:
        self.counts["error_frames"] += 1
        if msg.arbitration_id & CAN_ERR_BUSOFF:
            self.counts["bus_off"] += 1
            self._report_limited(t, "bus_off", "bus-off reported by the controller")

    def _report_limited(self, t: float, key: str, text: str) -> None:
        """Report ``text`` at most once per ``REPORT_EVERY`` s, saying how many were held back."""
        if t < self._quiet_until.get(key, -math.inf):
            self._unreported[key] = self._unreported.get(key, 0) + 1
            return
        held = self._unreported.pop(key, 0)
        self._report(t, text + (f" ({held} more in the last {REPORT_EVERY:g} s)" if held else ""))
        self._quiet_until[key] = t + REPORT_EVERY

    def _lose(self, t: float, why: str) -> None:
        self.counts["disconnects"] += 1
        self._report(t, f"bus lost ({why}); the plant keeps running, retrying in {self._backoff:.1f} s")
        self._count_lost(t)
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
            bus = self._open_bus()
        except (can.CanError, OSError, ValueError) as exc:
            self._report(t, f"bus still unavailable ({exc}); next try in {self._backoff:.1f} s")
            self._retry_later(t)
            return
        self._opened(bus)
        self.counts["reconnects"] += 1
        self._report(t, "bus back")


class NullLink:
    """No bus at all, in a ``BusLink``'s place: nothing arrives, nothing leaves (an offline
    run, whose codec plays the ECU)."""

    bus = None
    up = True
    lost = 0
    counts: dict[str, int] = {}

    def drain(self, t: float, arrival=None, until=None) -> list[tuple[can.Message, float]]:
        return []

    def send(self, t: float, msg: can.Message) -> bool:
        return False

    def close(self) -> None:
        pass


def _can_socket(bus: can.BusABC) -> socket.socket | None:
    """The SocketCAN socket under a python-can bus, if it has one."""
    sock = getattr(bus, "socket", None)
    family = getattr(socket, "AF_CAN", None)
    return sock if isinstance(sock, socket.socket) and family is not None and sock.family == family else None
