"""Receiving and transmitting frames of a matrix: the pieces both bus sides are built from.

``Receiver`` looks a frame up (exact id, or J1939 PGN whatever the source address), checks
length, CRC and alive counter, and decodes the mapped signals to SI, counting every frame by
outcome. ``Transmitter`` knows when each frame is due, encodes SI values, writes the alive
counter and the CRC as the frame goes out, and offers per-message bus-fault settings.
"""

import math
from dataclasses import dataclass

import can
import numpy as np

from epc_hil.codec.database import Binding, Matrix, Message, j1939_pgn
from epc_hil.codec.e2e import COUNTER_OK, COUNTER_REPEATED, COUNTER_SKIPPED
from epc_hil.codec.layout import join
from epc_hil.errors import EpcHilError

# Every received frame ends in exactly one of these.
OK = "ok"
CLAMPED = "clamped"  # applied, with at least one value clamped into its DBC range
UNKNOWN_ID = "unknown_id"
NOT_FOR_US = "not_for_us"  # a frame of the matrix this side does not listen to
NOT_DATA = "not_data"  # remote and error frames
WRONG_LENGTH = "wrong_length"
CRC_ERROR = "crc_error"
OUTCOMES = (OK, CLAMPED, UNKNOWN_ID, NOT_FOR_US, NOT_DATA, WRONG_LENGTH, CRC_ERROR,
            COUNTER_REPEATED, COUNTER_SKIPPED)
PROTECTION_ERRORS = (WRONG_LENGTH, CRC_ERROR, COUNTER_REPEATED, COUNTER_SKIPPED)

# A frame is due when simulated time is within this of its slot (float drift of k * period).
_SLOT_EPS = 1e-7  # s
_NOISE_BATCH = 4096

J1939_GLOBAL = 0xFF


class Inbox:
    """A message one side listens to: its mapped bindings and its alive-counter history."""

    def __init__(self, message: Message, bindings: tuple[Binding, ...]):
        self.message = message
        self.bindings = bindings
        self.big_endian = any(b.field.big_endian for b in bindings)
        self.last_counter: int | None = None
        self.t_last: float | None = None  # arrival of the last frame applied


class Receiver:
    """The receive path of one side; ``receive`` never raises."""

    def __init__(self, matrix: Matrix, bindings: tuple[Binding, ...], own_address: int | None):
        self.counts = dict.fromkeys(OUTCOMES, 0)
        self.inboxes = {m.name: Inbox(m, tuple(b for b in bindings if b.message == m.name))
                        for m in matrix.messages_of(bindings)}
        self._match_pgn = matrix.match_pgn
        self._own = own_address
        # Frames of the matrix this side does not listen to are told apart from strangers.
        self._exact: dict[tuple[int, bool], Inbox | str] = {}
        self._by_pgn: dict[int, Inbox | str] = {}
        for m in matrix.messages.values():
            target = self.inboxes.get(m.name, NOT_FOR_US)
            self._exact[(matrix.send_id(m), m.is_extended)] = target
            if m.is_extended:
                self._by_pgn[m.pgn] = target

    @property
    def protection_errors(self) -> int:
        return sum(self.counts[k] for k in PROTECTION_ERRORS)

    def _find(self, msg: can.Message) -> Inbox | str | None:
        hit = self._exact.get((msg.arbitration_id, msg.is_extended_id))
        if hit is not None or not (msg.is_extended_id and self._match_pgn):
            return hit
        pgn, destination = j1939_pgn(msg.arbitration_id)
        hit = self._by_pgn.get(pgn)
        if isinstance(hit, Inbox) and destination not in (None, J1939_GLOBAL, self._own):
            return NOT_FOR_US
        return hit

    def receive(self, msg: can.Message, t: float) -> tuple[Inbox, list[float]] | None:
        """The inbox and SI values (in ``inbox.bindings`` order) of a frame that passes, else None."""
        if msg.is_error_frame or msg.is_remote_frame:
            return self._count(NOT_DATA)
        box = self._find(msg)
        if not isinstance(box, Inbox):
            return self._count(box or UNKNOWN_ID)
        data = msg.data
        if data is None or len(data) != box.message.length:
            return self._count(WRONG_LENGTH)
        e2e = box.message.e2e
        if e2e is not None:
            if data[e2e.crc_byte] != e2e.crc(data):
                return self._count(CRC_ERROR)
            counter = e2e.counter(data)
            verdict = e2e.check_counter(counter, box.last_counter)
            box.last_counter = counter  # resynchronise on whatever came, so one loss costs one frame
            if verdict != COUNTER_OK:
                return self._count(verdict)
        le = int.from_bytes(data, "little")
        be = int.from_bytes(data, "big") if box.big_endian else 0
        values, outcome = [], OK
        for b in box.bindings:
            f = b.field
            raw = f.take(le, be)
            if raw < f.raw_lo or raw > f.raw_hi:
                raw, outcome = min(max(raw, f.raw_lo), f.raw_hi), CLAMPED
            values.append(b.to_si(raw))
        box.t_last = t
        self.counts[outcome] += 1
        return box, values

    def _count(self, outcome: str) -> None:
        self.counts[outcome] += 1
        return None


@dataclass
class TxSettings:
    """Bus-fault hooks of one transmitted message, read as each frame goes out."""

    enabled: bool = True
    counter_mode: str = "normal"  # "normal" (+1), "freeze" (+0) or "skip" (+2 per frame)
    corrupt_crc: bool = False


_COUNTER_STEP = {"normal": 1, "freeze": 0, "skip": 2}


class Outbox:
    """A message one side sends: its arbitration id, bindings, fixed bits and schedule."""

    def __init__(self, matrix: Matrix, message: Message, bindings: tuple[Binding, ...]):
        self.message = message
        self.arbitration_id = matrix.send_id(message)
        self.bindings = bindings
        self.settings = TxSettings()
        self.counter = 0
        self.slot: int | None = None  # index of the cycle slot last served
        # Counter and CRC bits are overwritten when the frame is sealed.
        mapped = {b.field.name for b in bindings}
        unmapped = [f for f in message.fields if f.name not in mapped]
        self.base_le = sum(f.place(f.raw_initial) for f in unmapped if not f.big_endian)
        self.base_be = sum(f.place(f.raw_initial) for f in unmapped if f.big_endian)


class Transmitter:
    """The transmit path of one side: schedule, encoding, counter, CRC and fault hooks."""

    def __init__(self, matrix: Matrix, bindings: tuple[Binding, ...], seed: int | None = None):
        self.outboxes = {m.name: Outbox(matrix, m, tuple(b for b in bindings if b.message == m.name))
                         for m in matrix.messages_of(bindings)}
        self._cyclic = tuple(box for box in self.outboxes.values() if box.message.cycle_time)
        self.settings = {name: box.settings for name, box in self.outboxes.items()}
        self.clamped = 0  # values clamped into their DBC range on the way out
        self.sent = 0
        self._rng = np.random.default_rng(seed)
        self._noise = self._rng.standard_normal(_NOISE_BATCH)
        self._noise_at = 0

    def due(self, t: float) -> list[Outbox]:
        """The cyclic messages whose next slot has come at time ``t`` (at most one frame each)."""
        due = []
        for box in self._cyclic:
            slot = math.floor((t + _SLOT_EPS) / box.message.cycle_time)
            if slot != box.slot:
                box.slot = slot
                due.append(box)
        return due

    def reset(self) -> None:
        for box in self.outboxes.values():
            box.slot, box.counter = None, 0

    def _gauss(self) -> float:
        if self._noise_at == _NOISE_BATCH:
            self._noise, self._noise_at = self._rng.standard_normal(_NOISE_BATCH), 0
        self._noise_at += 1
        return self._noise[self._noise_at - 1]

    def encode(self, box: Outbox, values, t: float) -> can.Message | None:
        """The frame carrying SI ``values`` (``box.bindings`` order), or None if sending is off."""
        settings = box.settings
        if not settings.enabled:
            return None
        le, be = box.base_le, box.base_be
        for b, value in zip(box.bindings, values):
            if b.noise:
                value += b.noise * self._gauss()
            if b.quantum:
                value = round(value / b.quantum) * b.quantum
            x = value * b.gain + b.bias
            f = b.field
            if not x >= f.raw_lo - 0.5 or not x < f.raw_hi + 0.5:
                if x != x:
                    raise EpcHilError(f"cannot send {b.name} = {value} in {box.message.name}.{f.name} at t = {t:.6f} s")
                x = min(max(x, f.raw_lo), f.raw_hi)
                self.clamped += 1
            raw = math.floor(x + 0.5)
            if f.big_endian:
                be |= f.place(raw)
            else:
                le |= f.place(raw)
        payload = join(le, be, box.message.length)
        e2e = box.message.e2e
        if e2e is not None:
            e2e.seal(payload, box.counter)
            box.counter = (box.counter + _COUNTER_STEP[settings.counter_mode]) % e2e.modulus
            if settings.corrupt_crc:
                payload[e2e.crc_byte] ^= 0xFF
        self.sent += 1
        return can.Message(timestamp=t, arbitration_id=box.arbitration_id, is_extended_id=box.message.is_extended,
                           data=payload, is_fd=box.message.length > 8, check=False)
