"""The loop's side of the bus: send, drain without blocking, and outlive the bus going away.

An interface taken down or an adapter pulled out must not stop the plant: the link closes the
bus, reports it, drops what would have been sent (nothing queues up while the bus is gone) and
reopens it with a doubling back-off. Error frames and bus-off are counted and reported.
"""

import argparse
import importlib
import inspect
import itertools
import sys
from collections.abc import Callable

import can
import can.cli

from epc_hil.errors import ConfigError

CAN_ERR_BUSOFF = 0x40  # error class bit of a SocketCAN error frame (linux/can/error.h)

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
             "disconnects", "reconnects"), 0)
        self.bus: can.BusABC | None = open_bus(opener)  # failing now: the configuration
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


class NullLink:
    """No bus at all, in a ``BusLink``'s place: nothing arrives, nothing leaves (an offline
    run, whose codec plays the ECU)."""

    bus = None
    up = True
    counts: dict[str, int] = {}

    def drain(self, t: float) -> list[can.Message]:
        return []

    def send(self, t: float, msg: can.Message) -> bool:
        return False

    def close(self) -> None:
        pass
