"""The live-view options that ``epc-hil run`` and ``epc-hil demo`` share: --stream, --stream-rate, --ui."""

from collections.abc import Callable
from contextlib import contextmanager

from epc_hil.cli._options import rate
from epc_hil.live.dashboard import Dashboard, scenario_progress
from epc_hil.live.feed import DEFAULT_RATE, Publisher
from epc_hil.live.server import DEFAULT_PORT, parse_address
from epc_hil.live.stream import UdpStream


def add_live_arguments(parser) -> None:
    parser.add_argument("--stream", metavar="udp://HOST:PORT",
                        help="send the plant's states, duties, faults and the loop's figures as JSON "
                             "datagrams (PlotJuggler's UDP server, e.g. udp://127.0.0.1:9870)")
    parser.add_argument("--stream-rate", type=rate, default=DEFAULT_RATE, metavar="HZ",
                        help="snapshots per second of the loop's clock for --stream and --ui "
                             "(default: %(default)s)")
    parser.add_argument("--ui", nargs="?", const=str(DEFAULT_PORT), metavar="[HOST:]PORT",
                        help="serve a page with live plots, pause/run/reset and fault injection, and "
                             f"its JSON API (default 127.0.0.1:{DEFAULT_PORT}; on another address "
                             "changes need the token printed at start)")


class LiveViews:
    """What the options ask for, opened before the emulator so that a bad address or a port in
    use is refused before any log is written, then attached to each emulator run in turn (the
    demo runs two); closed at the end of the ``with`` block. One ``Publisher`` feeds both views:
    a snapshot is taken and encoded once for the two."""

    def __init__(self, args, extra: Callable[[], dict] | None = None):
        self.lines, sinks = [], []
        self.stream = self.dashboard = None
        if args.stream:
            self.stream = UdpStream(args.stream)
            sinks.append(self.stream)
            self.lines.append(f"  streaming to {args.stream} at {args.stream_rate:g} Hz "
                              "(JSON datagrams, PlotJuggler's UDP server)")
        if args.ui is not None:
            self.dashboard = Dashboard(parse_address(args.ui), rate=args.stream_rate)
            sinks.append(self.dashboard)
            token = " (pause, reset and faults need the token in it)" if self.dashboard.token else ""
            self.lines.append(f"  the page: {self.dashboard.url}{token}")
        self.observers = [Publisher(sinks, args.stream_rate, extra)] if sinks else []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.stream is not None:
            self.stream.close()
        if self.dashboard is not None:
            self.dashboard.close()

    @contextmanager
    def attached(self, emulator):
        emulator.observers.extend(self.observers)
        if self.dashboard is not None:
            self.dashboard.serve(emulator, lambda: scenario_progress(emulator))
        try:
            yield self
        finally:
            for observer in self.observers:
                emulator.observers.remove(observer)
            self.publish()

    def summary(self) -> str | None:
        """What the views could not take at once, for the run's summary; None without views."""
        parts = []
        if self.stream is not None:
            parts.append(f"stream datagrams sent {self.stream.sent} dropped {self.stream.dropped}")
        if self.dashboard is not None:
            parts.append(f"page updates dropped {self.dashboard.dropped}")
        return "live views: " + "  ".join(parts) if parts else None

    def publish(self) -> None:
        """The page's faults and verdicts as they are now: after a run, and after its outcome."""
        if self.dashboard is not None:
            self.dashboard.publish()
