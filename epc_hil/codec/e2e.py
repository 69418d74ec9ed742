"""End-to-end protection of a frame: CRC-8 SAE J1850 and an alive counter.

The layout follows AUTOSAR E2E profile 1 with data ID mode "both bytes": the CRC runs over
the data ID's low byte, its high byte, then every payload byte except the CRC's own, in
payload order. The CRC is CRC-8/SAE-J1850 of the reveng catalogue (polynomial 0x1D, init
0xFF, no reflection, xorout 0xFF, check value 0x4B for b"123456789"); AUTOSAR's
``Crc_CalculateCRC8`` is the same function. The zero-init, zero-xorout variant of the same
polynomial (CRC-8/GSM-A, check 0x37) is a different CRC and does not interoperate.
"""

from dataclasses import dataclass, field

CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOROUT = 0xFF


def _crc8_table() -> bytes:
    table = bytearray(256)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[byte] = crc
    return bytes(table)


_TABLE = _crc8_table()


def crc8_j1850(data: bytes | bytearray) -> int:
    """CRC-8/SAE-J1850 of ``data``."""
    crc = CRC8_INIT
    for byte in data:
        crc = _TABLE[crc ^ byte]
    return crc ^ CRC8_XOROUT


# Outcomes of the counter check.
COUNTER_OK, COUNTER_REPEATED, COUNTER_SKIPPED = "ok", "counter_repeated", "counter_skipped"


@dataclass(frozen=True)
class Protection:
    """Where a message carries its CRC and counter, and the data ID its CRC covers."""

    data_id: int
    crc_byte: int  # index of the payload byte holding the CRC
    counter_byte: int  # the counter lies within one byte,
    counter_bit: int  # from this bit (0 = least significant) up,
    counter_bits: int  # this wide
    _start: int = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        # The data ID opens every CRC: fold it in once.
        start = _TABLE[_TABLE[CRC8_INIT ^ (self.data_id & 0xFF)] ^ (self.data_id >> 8)]
        object.__setattr__(self, "_start", start)

    @property
    def modulus(self) -> int:
        return 1 << self.counter_bits

    def crc(self, payload: bytes | bytearray) -> int:
        """The CRC the frame must carry (its own CRC byte is left out of the sum)."""
        crc = self._start
        for byte in payload[:self.crc_byte]:
            crc = _TABLE[crc ^ byte]
        for byte in payload[self.crc_byte + 1:]:
            crc = _TABLE[crc ^ byte]
        return crc ^ CRC8_XOROUT

    def counter(self, payload: bytes | bytearray) -> int:
        return (payload[self.counter_byte] >> self.counter_bit) & ((1 << self.counter_bits) - 1)

    def seal(self, payload: bytearray, counter: int) -> None:
        """Write ``counter`` and then the CRC into ``payload`` in place."""
        mask = ((1 << self.counter_bits) - 1) << self.counter_bit
        k = self.counter_byte
        payload[k] = (payload[k] & ~mask) | ((counter << self.counter_bit) & mask)
        payload[self.crc_byte] = self.crc(payload)

    def check_counter(self, counter: int, last: int | None) -> str:
        """Judge a received counter against the last one accepted (None: nothing yet)."""
        if last is None:
            return COUNTER_OK
        delta = (counter - last) % (1 << self.counter_bits)
        if delta == 1:
            return COUNTER_OK
        return COUNTER_REPEATED if delta == 0 else COUNTER_SKIPPED
