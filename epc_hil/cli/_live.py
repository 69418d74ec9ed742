"""The live-view options that ``epc-hil run`` and ``epc-hil demo`` share: --stream, --stream-rate."""

import argparse
from contextlib import contextmanager

from epc_hil.live.stream import DEFAULT_RATE, UdpStream


def add_live_arguments(parser) -> None:
    parser.add_argument("--stream", metavar="udp://HOST:PORT",
                        help="send the plant's states, duties, faults and the loop's figures as JSON "
                             "datagrams (PlotJuggler's UDP server, e.g. udp://127.0.0.1:9870)")
    parser.add_argument("--stream-rate", type=_rate, default=DEFAULT_RATE, metavar="HZ",
                        help="datagrams per second of --stream (default: %(default)s)")


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value <= 10_000:
        raise argparse.ArgumentTypeError(f"must be a rate in (0, 10000] Hz: {text!r}")
    return value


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
