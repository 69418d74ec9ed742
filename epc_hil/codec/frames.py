"""Receiving and transmitting frames of a matrix: the pieces both bus sides are built from.

``Receiver`` looks a frame up (exact id, or J1939 PGN whatever the source address), checks
length, CRC and alive counter, and decodes the mapped signals to SI, counting every frame by
outcome. ``Transmitter`` knows when each frame is due, encodes SI values, writes the alive
counter and the CRC as the frame goes out, and offers per-message bus-fault settings.

Both run every period, so each message's packing and unpacking is a function generated at set-up
with its numbers written in (cantools' general encoder would cost tens of microseconds per frame).
"""

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from epc_hil.codec.database import Binding, Matrix, Message, j1939_pgn
from epc_hil.codec.e2e import (COUNTER_OK, COUNTER_REPEATED, COUNTER_SKIPPED, COUNTER_SOME_LOST, COUNTER_SYNC,
                               CRC_ERROR, Check)
from epc_hil.codec.layout import join
from epc_hil.errors import EpcHilError

# Every received frame ends in exactly one of these.
OK = "ok"
CLAMPED = "clamped"  # applied, with at least one value clamped into its DBC range
UNKNOWN_ID = "unknown_id"
NOT_FOR_US = "not_for_us"  # a frame of the matrix this side does not listen to
NOT_DATA = "not_data"  # remote and error frames
WRONG_LENGTH = "wrong_length"
OUTCOMES = (OK, CLAMPED, UNKNOWN_ID, NOT_FOR_US, NOT_DATA, WRONG_LENGTH, CRC_ERROR,
            COUNTER_REPEATED, COUNTER_SKIPPED, COUNTER_SOME_LOST, COUNTER_SYNC)
PROTECTION_ERRORS = (WRONG_LENGTH, CRC_ERROR, COUNTER_REPEATED, COUNTER_SKIPPED)
_APPLIED = (COUNTER_OK, COUNTER_SOME_LOST)  # counter outcomes whose frame is applied

# A frame is due when simulated time is within this of its slot (float drift of k * period).
_SLOT_EPS = 1e-7  # s
# ``due`` looks again this much (relative to the time, at least 1 ns) before a slot's start: far
# more than the rounding of its arithmetic, far less than a period.
_LOOK_MARGIN = 1e-9
_NOISE_BATCH = 4096

J1939_GLOBAL = 0xFF


class Inbox:
    """A message one side listens to: its mapped bindings and its E2E check state."""

    def __init__(self, message: Message, bindings: tuple[Binding, ...]):
        self.message = message
        self.bindings = bindings
        self.big_endian = any(b.field.big_endian for b in bindings)
        self.unpack = _unpacker(tuple((b.field.big_endian, b.field.shift, b.field.mask, b.field.signed, b.raw_lo,
                                       b.raw_hi, b.bias, b.gain, b.si_lo, b.si_hi) for b in bindings))
        self.check = Check(message.e2e, message.cycle_time) if message.e2e is not None else None
        self.t_last: float | None = None  # arrival of the last frame applied
        # The bits the mapped signals take in each payload integer, and the last decoded frame's
        # bits with its values and whether one was clamped: a frame whose signals repeat it (its
        # counter and CRC moved on; sensors and duties hold their values most periods) is not
        # decoded again.
        self.le_bits = self.be_bits = 0
        for b in bindings:
            if b.field.big_endian:
                self.be_bits |= b.field.place(-1)
            else:
                self.le_bits |= b.field.place(-1)
        self.decoded: tuple[tuple[int, int], tuple[float, ...], bool] | None = None


class Receiver:
    """The receive path of one side; ``receive`` never raises."""

    def __init__(self, matrix: Matrix, bindings: tuple[Binding, ...], own_address: int | None):
        self.counts = dict.fromkeys(OUTCOMES, 0)
        # The verdict on the latest frame, and its message if it is one this side listens to.
        self.last_outcome: str | None = None
        self.last_message: str | None = None
        self.inboxes = {m.name: Inbox(m, tuple(b for b in bindings if b.message == m.name))
                        for m in matrix.messages_of(bindings)}
        self._match_pgn = matrix.match_pgn
        self.own_address = own_address
        # Frames of the matrix this side does not listen to are told apart from strangers. A
        # frame is known by its identifier and its format: a CAN FD frame with the identifier
        # of a classical CAN message is no such message (nor the reverse).
        self._exact: dict[tuple[int, bool, bool], Inbox | str] = {}
        self._by_pgn: dict[tuple[int, bool], Inbox | str] = {}
        for m in matrix.messages.values():
            target = self.inboxes.get(m.name, NOT_FOR_US)
            self._exact[(matrix.send_id(m), m.is_extended, m.is_fd)] = target
            if m.is_extended:
                self._by_pgn[(m.pgn, m.is_fd)] = target

    @property
    def protection_errors(self) -> int:
        return sum(self.counts[k] for k in PROTECTION_ERRORS)

    def _find(self, msg: can.Message) -> Inbox | str | None:
        """What a frame whose identifier and format are no message's exactly is: by PGN, or none."""
        if msg.arbitration_id >> (29 if msg.is_extended_id else 11):
            return None  # more bits than an identifier has: no frame CAN could carry
        if not (msg.is_extended_id and self._match_pgn):
            return None
        pgn, destination = j1939_pgn(msg.arbitration_id)
        hit = self._by_pgn.get((pgn, bool(msg.is_fd)))
        if isinstance(hit, Inbox) and destination not in (None, J1939_GLOBAL, self.own_address):
            return NOT_FOR_US
        return hit

    def receive(self, msg: can.Message, t: float) -> tuple[Inbox, tuple[float, ...]] | None:
        """The inbox and SI values (in ``inbox.bindings`` order) of a frame that passes, else None."""
        self.last_message = None
        if msg.is_error_frame or msg.is_remote_frame:
            return self._count(NOT_DATA)
        # Most frames are a message's exactly (whose identifier has no more bits than it may).
        box = self._exact.get((msg.arbitration_id, msg.is_extended_id, bool(msg.is_fd))) or self._find(msg)
        if not isinstance(box, Inbox):
            return self._count(box or UNKNOWN_ID)
        self.last_message = box.message.name
        data = msg.data
        if data is None or len(data) != box.message.length:
            return self._count(WRONG_LENGTH)
        if box.check is not None:
            outcome = box.check.frame(data, t)
            if outcome not in _APPLIED:
                return self._count(outcome)
        else:
            outcome = OK
        le = int.from_bytes(data, "little")
        be = int.from_bytes(data, "big") if box.big_endian else 0
        bits = (le & box.le_bits, be & box.be_bits)
        if box.decoded is None or box.decoded[0] != bits:
            box.decoded = (bits, *box.unpack(le, be))
        _, values, clamped = box.decoded
        if clamped and outcome == OK:
            outcome = CLAMPED  # frames lost say more than a clamp
        box.t_last = t
        self.counts[outcome] += 1  # as ``_count``, inline: this is most frames' end
        self.last_outcome = outcome
        return box, values

    def reset(self) -> None:
        """Forget what was received, as a power cycle would (the counts stay)."""
        for box in self.inboxes.values():
            box.t_last = None
            if box.check is not None:
                box.check.reset()

    def _count(self, outcome: str) -> None:
        self.counts[outcome] += 1
        self.last_outcome = outcome


@dataclass
class TxSettings:
    """Bus-fault hooks of one transmitted message, read as each frame goes out."""

    enabled: bool = True
    counter: str = "normal"  # "normal" (+1), "freeze" (+0) or "skip" (+2 per frame)
    corrupt_crc: bool = False


_COUNTER_STEP = {"normal": 1, "freeze": 0, "skip": 2}


class Outbox:
    """A message one side sends: its arbitration id, bindings, fixed bits and schedule."""

    def __init__(self, matrix: Matrix, message: Message, bindings: tuple[Binding, ...]):
        self.message = message
        self.arbitration_id = matrix.send_id(message)
        self.bindings = bindings
        self.big_endian = any(f.big_endian for f in message.fields)
        # The sensor's noise and step, for a message that has any (most have none).
        self.shape = tuple((b.noise, b.quantum) for b in bindings) if any(b.noise or b.quantum for b in bindings) \
            else None
        # Unmapped signals send their initial value; the counter's bits are left clear for its
        # ``counter_words``, the CRC's are overwritten on sealing.
        mapped = {b.field.name for b in bindings}
        unmapped = [f for f in message.fields if f.name not in mapped]
        self.base_le = sum(f.place(f.raw_initial) for f in unmapped if not f.big_endian)
        self.base_be = sum(f.place(f.raw_initial) for f in unmapped if f.big_endian)
        if message.e2e is not None:
            mask = message.e2e.counter_mask
            self.base_le &= ~mask
            self.base_be &= ~int.from_bytes(mask.to_bytes(message.length, "little"), "big")
        self.pack = _packer(tuple((b.gain, b.bias, b.raw_lo, b.raw_hi, b.field.big_endian, b.field.shift,
                                   b.field.mask, b.name) for b in bindings), self.base_le, self.base_be)
        self.settings = TxSettings()
        # The last values encoded without a clamp and their payload integers (before the
        # counter): values that repeat them (most periods) are not packed again.
        self.encoded: tuple[list | None, tuple[int, int]] = (None, (0, 0))
        self.counter = -1  # the alive counter last sent; the first frame carries 0
        self.slot: int | None = None  # index of the cycle slot last served
        self.next_at = -math.inf  # the slot cannot move on before this time (``Transmitter.due``)


class Transmitter:
    """The transmit path of one side: schedule, encoding, counter, CRC and fault hooks."""

    def __init__(self, matrix: Matrix, bindings: tuple[Binding, ...], seed: int | None = None):
        self.outboxes = {m.name: Outbox(matrix, m, tuple(b for b in bindings if b.message == m.name))
                         for m in matrix.messages_of(bindings)}
        self._cyclic = tuple(box for box in self.outboxes.values() if box.message.cycle_time)
        self.settings = {name: box.settings for name, box in self.outboxes.items()}
        self._names = {box.arbitration_id: name for name, box in self.outboxes.items()}
        self.origin = 0.0  # s: the schedule's time zero
        # Values clamped into their DBC range on the way out, by the plant variable they carry.
        self.clamped_by: dict[str, int] = {}
        # Before this time no cyclic message's slot can move on (each box's ``next_at``), so
        # ``due`` need not look (most periods send nothing); forgotten when the schedule moves.
        self._quiet_until = -math.inf
        self._t_due = -math.inf  # the time ``due`` last looked at: earlier times take the look too
        self.sent = 0
        # The sensors' noise, drawn a batch at a time from the first value a message needs: most
        # matrices have none, and a generator with its first batch costs 0.4 ms to set up.
        self._seed, self._rng = seed, None
        self._noise: list[float] = []
        self._noise_at = 0
        self._applied: dict[str, dict] | None = None  # the settings last applied

    @property
    def clamped(self) -> int:
        """Values clamped into their DBC range on the way out, in all."""
        return sum(self.clamped_by.values())

    def message_of(self, frame: can.Message) -> str:
        return self._names.get(frame.arbitration_id, "")

    def readdress(self, address: int) -> None:
        """Every 29-bit frame from now on carries J1939 source address ``address``."""
        for box in self.outboxes.values():
            if box.message.is_extended:
                box.arbitration_id = (box.arbitration_id & ~0xFF) | address
        self._names = {box.arbitration_id: name for name, box in self.outboxes.items()}

    def apply(self, settings: dict[str, dict]) -> None:
        """Reset every message's ``TxSettings``, then set the given ones (by message name)."""
        # The scenario engine hands over the settings every period; the same ones are in place.
        if settings == self._applied:
            return
        if unknown := set(settings) - set(self.outboxes):
            raise EpcHilError(f"transmit settings for {sorted(unknown)[0]!r}, which this side does not send")
        for name, box in self.outboxes.items():
            wanted = settings.get(name, {})
            if unknown := set(wanted) - set(vars(box.settings)):
                raise EpcHilError(f"{name}: no transmit setting {sorted(unknown)[0]!r}")
            fresh = TxSettings(**wanted)
            if fresh.counter not in _COUNTER_STEP:
                raise EpcHilError(f"{name}: counter setting {fresh.counter!r} is not one of {', '.join(_COUNTER_STEP)}")
            vars(box.settings).update(vars(fresh))  # in place: holders of the object see it
        self._applied = {name: dict(wanted) for name, wanted in settings.items()}

    def due(self, t: float) -> list[Outbox]:
        """The cyclic messages whose next slot has come at time ``t`` (at most one frame each).

        Slots lie on a fixed grid (origin + phase + k * cycle), so late calls neither drift nor burst.
        """
        if self._t_due <= t < self._quiet_until:
            return []
        forward = self._t_due <= t  # then only the slots whose next start has come can have moved on
        due = []
        quiet_until = math.inf
        origin = self.origin
        for box in self._cyclic:
            if not forward or t >= box.next_at:
                phase, cycle = box.message.phase, box.message.cycle_time
                slot = math.floor((t - origin - phase + _SLOT_EPS) / cycle)
                if slot != box.slot and slot >= 0:
                    box.slot = slot
                    due.append(box)
                # The next slot's start (slot 0's before the first); conditionals cost less than max() and abs().
                next_at = origin + phase + (slot + 1 if slot >= 0 else 0) * cycle - _SLOT_EPS
                box.next_at = next_at - _LOOK_MARGIN * (1.0 + (next_at if next_at >= 0.0 else -next_at))
            if box.next_at < quiet_until:
                quiet_until = box.next_at
        self._t_due, self._quiet_until = t, quiet_until
        return due

    def reset(self) -> None:
        self._quiet_until = -math.inf
        for box in self.outboxes.values():
            box.slot, box.next_at, box.counter = None, -math.inf, -1

    def start(self, t: float) -> None:
        """Lay the schedule from ``t`` on: each message's next frame at t + its start delay."""
        self.origin = t
        self._quiet_until = -math.inf
        for box in self.outboxes.values():
            box.slot, box.next_at = None, -math.inf

    def _gauss(self) -> float:
        if self._noise_at == len(self._noise):
            if self._rng is None:
                self._rng = np.random.default_rng(self._seed)
            self._noise, self._noise_at = self._rng.standard_normal(_NOISE_BATCH).tolist(), 0
        self._noise_at += 1
        return self._noise[self._noise_at - 1]

    def _sensed(self, shape, values) -> list[float]:
        """The values as the sensors give them: noise added, then rounded to the sensor's step."""
        sensed = []
        for (noise, quantum), value in zip(shape, values):
            if noise:
                value += noise * self._gauss()
            if quantum:
                value = round(value / quantum) * quantum
            sensed.append(value)
        return sensed

    def encode(self, box: Outbox, values: list, t: float) -> can.Message | None:
        """The frame carrying SI ``values`` (``box.bindings`` order), or None if sending is off."""
        settings = box.settings
        if not settings.enabled:
            return None
        if box.shape is not None:
            values = self._sensed(box.shape, values)
        if values == box.encoded[0]:
            le, be = box.encoded[1]
        else:
            packed = box.pack(values, self.clamped_by)
            if packed is None:
                raise _unsendable(box, values, t)
            le, be, clamped = packed
            if not clamped:  # a clamp is counted in every frame that has it
                box.encoded = (list(values), (le, be))
        e2e = box.message.e2e
        if e2e is not None:  # the counter goes in with the signals, the CRC once the bytes are there
            box.counter = (box.counter + _COUNTER_STEP[settings.counter]) % e2e.modulus
            le |= e2e.counter_words[box.counter]
        length = box.message.length
        payload = join(le, be, length) if box.big_endian else bytearray(le.to_bytes(length, "little"))
        if e2e is not None:
            e2e.close(payload)
            if settings.corrupt_crc:
                payload[e2e.crc_byte] ^= 0xFF
        self.sent += 1
        # By position (timestamp, arbitration_id, is_extended_id, is_remote_frame, is_error_frame,
        # channel, dlc, data, is_fd): python-can matches keywords in Python, at twice the cost.
        return can.Message(t, box.arbitration_id, box.message.is_extended, False, False, None, length, payload,
                           length > 8)


def _unsendable(box: Outbox, values, t: float) -> EpcHilError:
    name, value, signal = next((b.name, v, b.field.name) for b, v in zip(box.bindings, values) if v != v)
    return EpcHilError(f"cannot send {name} = {value} in {box.message.name}.{signal} at t = {t:.6f} s")


# Each message's packing and unpacking is one function generated at set-up from its bindings'
# numbers, written into the code: a loop over a table of them costs several times more per
# frame. The code is made of the loader's numbers and names only. A function is made once per
# process for its numbers (writing them out costs more than the rest of a codec's set-up), so
# numbers that compare equal share it: the loader's are integers (raw counts, bits) and floats
# (gains and biases from divisions, SI bounds from INPUT_DOMAIN or infinite), and the one
# such pair they can form, a bias of 0.0 or -0.0, gives the same raw counts and SI values.

@functools.lru_cache(maxsize=256)
def _unpacker(plan: tuple[tuple, ...]) -> Callable[[int, int], tuple[tuple[float, ...], bool]]:
    """``unpack(le, be)``: the SI values of the payload integers, and whether one was clamped,
    for a plan of (big_endian, shift, mask, signed, raw_lo, raw_hi, bias, gain, si_lo, si_hi)
    per binding.

    raw = (word >> shift) & mask, two's complement if signed, clamped to [raw_lo, raw_hi]; si =
    (raw - bias) / gain, held in [si_lo, si_hi] against rounding (the loader made sure [raw_lo,
    raw_hi] decodes inside). Comparisons that cannot hold (an unsigned field's raw < 0, an
    infinite SI bound) are left out.
    """
    lines = ["def unpack(le, be):", "    clamped = False"]
    for k, (big, shift, mask, signed, lo, hi, bias, gain, si_lo, si_hi) in enumerate(plan):
        lines.append(f"    raw = ({'be' if big else 'le'} >> {shift}) & {mask}")
        if signed:
            lines.append(f"    if raw > {mask >> 1}:")
            lines.append(f"        raw -= {mask + 1}")
        least, most = (-(mask + 1) // 2, mask >> 1) if signed else (0, mask)
        tests = ([f"raw < {lo}"] if lo > least else []) + ([f"raw > {hi}"] if hi < most else [])
        if tests:
            lines.append(f"    if {' or '.join(tests)}:")
            lines.append(f"        raw, clamped = {lo} if raw < {lo} else {hi}, True")
        lines.append(f"    si = (raw - {bias!r}) / {gain!r}")
        held = "si"  # min() and max() would cost more
        if si_hi < math.inf:
            held = f"{si_hi!r} if si > {si_hi!r} else {held}"
        if si_lo > -math.inf:
            held = f"{si_lo!r} if si < {si_lo!r} else {held}"
        lines.append(f"    v{k} = {held}")
    lines.append(f"    return ({''.join(f'v{k}, ' for k in range(len(plan)))}), clamped")
    return _function("\n".join(lines) + "\n", "unpack")


@functools.lru_cache(maxsize=256)
def _packer(plan: tuple[tuple, ...], base_le: int, base_be: int) -> Callable[[list, dict], tuple | None]:
    """``pack(values, clamped_by)``: the payload integers (little- and big-endian reading) with
    SI ``values`` over ``base_le``/``base_be``, and whether one was clamped, each clamp counted in
    ``clamped_by`` by plant variable; None if a value is NaN. The plan has (gain, bias, raw_lo,
    raw_hi, big_endian, shift, mask, name) per value.

    x = si * gain + bias must lie in [raw_lo - 1/2, raw_hi + 1/2) to round into [raw_lo, raw_hi].
    """
    names = "".join(f"v{k}, " for k in range(len(plan)))
    lines = ["def pack(values, clamped_by):", f"    {names}= values",
             f"    le, be, clamped = {base_le}, {base_be}, False"]
    for k, (gain, bias, lo, hi, big, shift, mask, name) in enumerate(plan):
        lines += [f"    x = v{k} * {gain!r} + {bias!r}",
                  f"    if not {lo - 0.5!r} <= x < {hi + 0.5!r}:",
                  "        if x != x:",
                  "            return None",
                  f"        x, clamped = {lo} if x < {lo} else {hi}, True",
                  f"        clamped_by[{name!r}] = clamped_by.get({name!r}, 0) + 1",
                  f"    {'be' if big else 'le'} |= (floor(x + 0.5) & {mask}) << {shift}"]
    lines.append("    return le, be, clamped")
    return _function("\n".join(lines) + "\n", "pack")


def _function(source: str, name: str) -> Callable:
    """The function ``name`` that ``source`` defines."""
    scope = {"floor": math.floor}
    exec(compile(source, "<codec>", "exec"), scope)
    return scope[name]


class Node:
    """One end of the bus: a receiver of the frames it listens to, a transmitter of its own."""

    receiver: Receiver
    transmitter: Transmitter

    @property
    def counts(self) -> dict[str, int]:
        """Received frames by outcome (``OUTCOMES``)."""
        return self.receiver.counts

    @property
    def protection_errors(self) -> int:
        return self.receiver.protection_errors

    @property
    def tx_settings(self) -> dict[str, TxSettings]:
        """Bus-fault hooks by message name, for every message this side sends."""
        return self.transmitter.settings

    @functools.cached_property
    def by_pgn(self) -> dict[int, str]:
        """The messages this side sends by broadcast (PDU2) PGN: a J1939 request may ask for each."""
        return {box.message.pgn: name for name, box in self.transmitter.outboxes.items()
                if box.message.pgn is not None and (box.message.pgn >> 8) & 0xFF >= 240}
