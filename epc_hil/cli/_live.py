"""The live-view options that ``epc-hil run`` and ``epc-hil demo`` share: --stream, --stream-rate."""

from contextlib import contextmanager

from epc_hil.cli._options import rate
from epc_hil.live.stream import DEFAULT_RATE, UdpStream


def add_live_arguments(parser) -> None:
    parser.add_argument("--stream", metavar="udp://HOST:PORT",
                        help="send the plant's states, duties, faults and the loop's figures as JSON "
                             "datagrams (PlotJuggler's UDP server, e.g. udp://127.0.0.1:9870)")
    parser.add_argument("--stream-rate", type=rate, default=DEFAULT_RATE, metavar="HZ",
                        help="datagrams per second of --stream (default: %(default)s)")


class LiveViews:
    """What the options ask for, opened before the emulator so that a bad address is refused
    before any log is written, then attached to the loop for the run."""

    def __init__(self, args):
        self.views, self.lines = [], []
        if args.stream:
            self.views.append(UdpStream(args.stream, args.stream_rate))
            self.lines.append(f"  streaming to {args.stream} at {args.stream_rate:g} Hz "
                              "(JSON datagrams, PlotJuggler's UDP server)")

    @contextmanager
    def attached(self, emulator):
        emulator.observers.extend(self.views)
        try:
            yield self
        finally:
            for view in self.views:
                emulator.observers.remove(view)
                view.close()
