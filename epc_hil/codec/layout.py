"""Bit placement of DBC signals in a payload, as plain integer shifts.

A payload of n bytes read as one little-endian integer holds every Intel signal as a
contiguous bit field; read as a big-endian integer, it holds every Motorola signal so.
Packing and unpacking are then a shift and a mask per signal, computed once at load time
(cantools' general encoder costs tens of microseconds per frame; the loop has 100 us for all).
"""

import math
from dataclasses import dataclass

# Raw bounds computed from physical limits are snapped to integers within this much.
_SNAP = 1e-9


@dataclass(frozen=True)
class Field:
    """One DBC signal: its bits in the payload, its scaling and its raw limits."""

    name: str
    shift: int  # in the little-endian (Intel) or big-endian (Motorola) payload integer
    mask: int
    big_endian: bool
    signed: bool
    factor: float  # DBC value = raw * factor + offset
    offset: float
    raw_lo: int  # the DBC's [minimum, maximum] in raw counts, within the field's bits
    raw_hi: int
    raw_initial: int  # sent when no plant variable is mapped onto the signal
    unit: str

    @classmethod
    def from_signal(cls, signal, length: int) -> "Field":
        """Build from a ``cantools`` signal of a message of ``length`` bytes."""
        big_endian = signal.byte_order == "big_endian"
        if big_endian:
            # DBC start bit of a Motorola signal is its MSB, numbered within its byte from bit 7.
            msb = 8 * (length - 1 - signal.start // 8) + signal.start % 8
            shift = msb - signal.length + 1
        else:
            shift = signal.start
        if signed := signal.is_signed:
            bits_lo, bits_hi = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
        else:
            bits_lo, bits_hi = 0, (1 << signal.length) - 1
        factor, offset = float(signal.scale), float(signal.offset)
        raw_lo, raw_hi = bits_lo, bits_hi
        if signal.minimum is not None and signal.maximum is not None and signal.minimum < signal.maximum:
            a, b = counts_within((signal.minimum - offset) / factor, (signal.maximum - offset) / factor)
            raw_lo, raw_hi = max(bits_lo, a), min(bits_hi, b)
        initial = min(max(int(signal.raw_initial or 0), raw_lo), raw_hi)
        return cls(signal.name, shift, (1 << signal.length) - 1, big_endian, signed,
                   factor, offset, raw_lo, raw_hi, initial, signal.unit or "")

    def place(self, raw: int) -> int:
        """``raw`` placed in its payload integer (two's complement when signed)."""
        return (raw & self.mask) << self.shift


def counts_within(a: float, b: float) -> tuple[int, int]:
    """The first and last whole raw count between the raw values ``a`` and ``b`` (either order)."""
    a, b = min(a, b), max(a, b)
    return math.ceil(a - _SNAP), math.floor(b + _SNAP)


def join(le: int, be: int, length: int) -> bytearray:
    """The payload whose little-endian reading holds ``le`` and big-endian reading ``be``."""
    return bytearray((le | int.from_bytes(be.to_bytes(length, "big"), "little")).to_bytes(length, "little"))
