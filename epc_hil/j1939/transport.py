"""J1939-21 transport of messages of 9..1785 bytes: TP.BAM to everyone, TP.CMDT (RTS/CTS) to one.

``Transport`` holds one node's sessions, both ways, and is driven by the period loop: ``receive``
each TP.CM and TP.DT frame, ``poll(t)`` once per period for the frames due (the next BAM packet,
a CTS, an abort on a timeout). Times come from the caller's clock only, so a run on the virtual
clock repeats exactly. A malformed session (a packet count that does not fit the size, a packet
out of sequence, a peer's abort, a timeout) is counted in ``counts`` and dropped, never raised.
"""

import math
from collections import deque
from dataclasses import dataclass, field

TP_CM, TP_DT = 0xEC00, 0xEB00
RTS, CTS, EOMA, BAM, ABORT = 16, 17, 19, 32, 255
GLOBAL = 0xFF
MAX_SIZE = 1785  # 255 packets of 7 bytes

# J1939-21 5.10.2.4 timeouts (s) and abort reasons.
T1 = 0.75  # between two packets of a session being received
T2 = 1.25  # after a CTS, for its first packet
T3 = 1.25  # after the last packet sent (or the RTS), for a CTS or the end-of-message ack
T4 = 1.05  # after a CTS that holds the session open (0 packets), for the next CTS
ABORT_TIMEOUT, ABORT_BAD_SEQUENCE = 3, 7
BAM_SPACING = 0.05  # s between two BAM packets: J1939-21 allows 50..200 ms

# Every session ends in one of these; the counts are by outcome ("broadcast": a BAM sent whole,
# "delivered": a CMDT acknowledged by its receiver).
OUTCOMES = ("received", "broadcast", "delivered", "bad_announce", "bad_sequence", "timed_out", "aborted", "unexpected", "replaced")


def packets(size: int) -> int:
    return math.ceil(size / 7)


def _pgn_bytes(pgn: int) -> bytes:
    return pgn.to_bytes(3, "little")


def _padded(data: bytes, k: int) -> bytes:
    """Packet ``k`` (from 1): its sequence number, then 7 bytes of the message, 0xFF past its end."""
    return bytes([k]) + data[7 * (k - 1):7 * k].ljust(7, b"\xff")


@dataclass
class _Out:
    """A message being sent: by BAM (``peer`` GLOBAL) or by CMDT to ``peer``."""

    pgn: int
    data: bytes
    peer: int
    next_at: float  # BAM: when the next packet goes; CMDT: the deadline of the wait
    sequence: int = 1  # next packet to send
    to_send: int = 0  # CMDT: packets the last CTS allowed that are still to go
    announced: bool = False

    @property
    def n(self) -> int:
        return packets(len(self.data))


@dataclass
class _In:
    """A message being received from ``peer``: by BAM, or by CMDT to us."""

    pgn: int
    size: int
    peer: int
    bam: bool
    deadline: float
    max_per_cts: int = 0xFF
    expected: int = 1  # next sequence number
    allowed_to: int = 0  # CMDT: the last packet the last CTS asked for
    data: bytearray = field(default_factory=bytearray)


class Transport:
    """The transport sessions of one node; ``frames`` are (pgn, destination, data) to send."""

    def __init__(self, bam_spacing: float = BAM_SPACING):
        if not 0.05 <= bam_spacing <= 0.2:
            raise ValueError(f"BAM packets are 50..200 ms apart (J1939-21), not {bam_spacing * 1e3:g} ms")
        self.bam_spacing = bam_spacing
        self.counts = dict.fromkeys(OUTCOMES, 0)
        self._bam: _Out | None = None  # one BAM at a time (J1939-21)
        self._bam_done = -float("inf")  # when the last BAM's last packet went
        self._bam_queue: deque[_Out] = deque()
        self._out: dict[int, _Out] = {}  # CMDT by destination
        self._in: dict[tuple[int, bool], _In] = {}  # by (source, is BAM)
        self._frames: list[tuple[int, int, bytes]] = []

    @property
    def active(self) -> bool:
        """Whether ``poll`` has anything to do: a session open or a frame waiting."""
        return bool(self._bam or self._bam_queue or self._out or self._in or self._frames)

    @property
    def busy(self) -> bool:
        return self._bam is not None or bool(self._bam_queue) or bool(self._out)

    def reset(self) -> None:
        """Forget every session, as a power cycle does; the counts stay."""
        self._bam, self._out, self._in, self._frames = None, {}, {}, []
        self._bam_done = -float("inf")
        self._bam_queue.clear()

    # -- sending ------------------------------------------------------------------------------

    def send(self, pgn: int, data: bytes, destination: int, t: float) -> bool:
        """Start sending ``data`` (9..1785 bytes) as ``pgn``; False if a session to that
        destination is already open (the caller may try again later)."""
        if not 8 < len(data) <= MAX_SIZE:
            raise ValueError(f"the transport carries 9..{MAX_SIZE} bytes, not {len(data)}")
        out = _Out(pgn, bytes(data), destination, t)
        if destination == GLOBAL:
            self._bam_queue.append(out)
            return True
        if destination in self._out:
            return False
        self._out[destination] = out
        self._emit(destination, bytes([RTS, *len(data).to_bytes(2, "little"), out.n, 0xFF]) + _pgn_bytes(pgn))
        out.next_at = t + T3
        return True

    def poll(self, t: float) -> list[tuple[int, int, bytes]]:
        """The frames due at ``t``: BAM packets on their spacing, timeouts' aborts, CMDT packets."""
        if self._bam is None and self._bam_queue:
            # The spacing holds between sessions too: a burst of BAMs is no burst of frames.
            self._bam = self._bam_queue.popleft()
            self._bam.next_at = max(t, self._bam_done + self.bam_spacing)
        bam = self._bam
        if bam is not None and t >= bam.next_at - 1e-9:
            if not bam.announced:
                self._emit(GLOBAL, bytes([BAM, *len(bam.data).to_bytes(2, "little"), bam.n, 0xFF]) + _pgn_bytes(bam.pgn))
                bam.announced = True
            else:
                self._emit(GLOBAL, _padded(bam.data, bam.sequence), TP_DT)
                bam.sequence += 1
                if bam.sequence > bam.n:
                    self.counts["broadcast"] += 1
                    self._bam, self._bam_done = None, t
            bam.next_at = t + self.bam_spacing
        for peer, out in list(self._out.items()):
            while out.to_send:
                self._emit(peer, _padded(out.data, out.sequence), TP_DT)
                out.sequence += 1
                out.to_send -= 1
                out.next_at = t + T3
            if t > out.next_at:
                self._abort(peer, out.pgn, ABORT_TIMEOUT)
                del self._out[peer]
        for key, rx in list(self._in.items()):
            if t > rx.deadline:
                if not rx.bam:
                    self._abort(rx.peer, rx.pgn, ABORT_TIMEOUT)
                self.counts["timed_out"] += 1
                del self._in[key]
        frames, self._frames = self._frames, []
        return frames

    # -- receiving ----------------------------------------------------------------------------

    def receive(self, pgn: int, source: int, destination: int, data: bytes, t: float) -> tuple[int, int, bytes] | None:
        """One TP.CM or TP.DT frame addressed to us or to everyone; the (pgn, source, data) of a
        message it completes, else None."""
        if len(data) != 8:
            self.counts["bad_announce" if pgn == TP_CM else "bad_sequence"] += 1
            return None
        if pgn == TP_DT:
            return self._packet(source, destination == GLOBAL, data, t)
        control, size, n, limit, inner = data[0], int.from_bytes(data[1:3], "little"), data[3], data[4], int.from_bytes(data[5:8], "little")
        if control in (BAM, RTS):
            bam = control == BAM
            if bam != (destination == GLOBAL) or not 8 < size <= MAX_SIZE or n != packets(size):
                self.counts["bad_announce"] += 1  # an RTS left unanswered times out at its sender
                return None
            if (source, bam) in self._in:
                self.counts["replaced"] += 1
            rx = _In(inner, size, source, bam, t + T1, max_per_cts=limit or 0xFF)
            self._in[(source, bam)] = rx
            if not bam:
                self._clear_to_send(rx, t)
            return None
        if destination == GLOBAL:
            return None  # CTS, EOMA and abort are always to one node
        if control == ABORT:
            hit = self._out.pop(source, None)
            rx = self._in.pop((source, False), None)
            self.counts["aborted"] += (hit is not None) + (rx is not None)
            return None
        out = self._out.get(source)
        if out is None or inner != out.pgn:
            self.counts["unexpected"] += 1
            return None
        if control == CTS:
            count, start = data[1], data[2]
            if count == 0:
                out.next_at = t + T4
            elif not 1 <= start <= out.n or start + count - 1 > out.n:
                self._abort(source, out.pgn, ABORT_BAD_SEQUENCE)
                self.counts["bad_sequence"] += 1
                del self._out[source]
            else:
                out.sequence, out.to_send = start, count  # a repeated CTS asks for packets again
        elif control == EOMA:
            self.counts["delivered"] += 1
            del self._out[source]
        else:
            self.counts["unexpected"] += 1
        return None

    def _packet(self, source: int, bam: bool, data: bytes, t: float):
        rx = self._in.get((source, bam))
        if rx is None:
            self.counts["unexpected"] += 1
            return None
        if data[0] != rx.expected or (not bam and data[0] > rx.allowed_to):
            if not bam:
                self._abort(source, rx.pgn, ABORT_BAD_SEQUENCE)
            self.counts["bad_sequence"] += 1
            del self._in[(source, bam)]
            return None
        rx.data += data[1:]
        rx.expected += 1
        rx.deadline = t + T1
        if rx.expected <= packets(rx.size):
            if not bam and rx.expected > rx.allowed_to:
                self._clear_to_send(rx, t)
            return None
        del self._in[(source, bam)]
        if not bam:
            self._emit(source, bytes([EOMA, *rx.size.to_bytes(2, "little"), packets(rx.size), 0xFF]) + _pgn_bytes(rx.pgn))
        self.counts["received"] += 1
        return rx.pgn, source, bytes(rx.data[:rx.size])

    def _clear_to_send(self, rx: _In, t: float) -> None:
        count = min(packets(rx.size) - rx.expected + 1, rx.max_per_cts)
        rx.allowed_to = rx.expected + count - 1
        rx.deadline = t + T2
        self._emit(rx.peer, bytes([CTS, count, rx.expected, 0xFF, 0xFF]) + _pgn_bytes(rx.pgn))

    def _abort(self, peer: int, pgn: int, reason: int) -> None:
        self._emit(peer, bytes([ABORT, reason, 0xFF, 0xFF, 0xFF]) + _pgn_bytes(pgn))

    def _emit(self, destination: int, data: bytes, pgn: int = TP_CM) -> None:
        self._frames.append((pgn, destination, data))
