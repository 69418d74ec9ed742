"""End-to-end protection of a frame: AUTOSAR E2E profiles 1, 2, 5 and 11, or a custom CRC-8.

The standard profiles' CRCs come from ``autosar-e2e`` (import ``e2e``, C), which places the E2E
header as AUTOSAR's default layout does: P01, P02 and P11 have the CRC in byte k and the counter
in the low nibble of byte k + 1 (the data ID nibble, in mode "nibble", in its high nibble); P05
has the CRC-16 in bytes k, k + 1 (little-endian) and the counter in byte k + 2. P02 puts the
header at byte 0. Every CRC covers the whole payload but its own CRC bytes.

``Custom`` is a CRC-8 of any polynomial, initial value and final XOR over the data ID's bytes
(low then high, low only, or none) and the payload, with a counter of any range within one
byte. ``LEGACY_J1850`` is the instance that protected this project's matrix before it used
profile 1: CRC-8/SAE-J1850 as the reveng catalogue defines it (init 0xFF, xorout 0xFF) over data
ID low, high byte and the payload, counter 0..15. It looks like profile 1 and is not: profile 1
chains AUTOSAR's ``Crc_CalculateCRC8`` so that the sum starts at 0 and is not inverted, and it
counts 0..14.

The receive side is AUTOSAR's check state machine (``Check``), per message.
"""

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property, partial

import e2e as autosar

# Outcomes of the check; the receiver counts one per protected frame of the right length.
CRC_ERROR = "crc_error"  # CRC, or a counter or data ID nibble the profile does not allow
COUNTER_OK = "ok"  # in sequence, or the first frame (profile 1 and 2 INITIAL)
COUNTER_SOME_LOST = "counter_some_lost"  # frames lost, within the allowed jump: applied (OKSOMELOST)
COUNTER_SYNC = "counter_sync"  # in sequence again, continuity not yet confirmed: not applied (SYNC)
COUNTER_REPEATED = "counter_repeated"  # the last counter again (REPEATED)
COUNTER_SKIPPED = "counter_skipped"  # jumped further than allowed (WRONGSEQUENCE)

PROFILES = ("P01", "P02", "P05", "P11", "custom")
DATA_ID_MODES = {
    "P01": {"both": autosar.p01.E2E_P01_DATAID_BOTH, "alt": autosar.p01.E2E_P01_DATAID_ALT,
            "low": autosar.p01.E2E_P01_DATAID_LOW, "nibble": autosar.p01.E2E_P01_DATAID_NIBBLE},
    "P11": {"both": autosar.p11.E2E_P11_DATAID_BOTH, "nibble": autosar.p11.E2E_P11_DATAID_NIBBLE},
    "custom": {"both": 2, "low": 1, "none": 0},  # how many data ID bytes open the sum
}
_P01_P02_COUNTER_CAP = 14  # AUTOSAR saturates MaxDeltaCounter and NoNewOrRepeatedDataCounter here


@dataclass(frozen=True)
class Layout:
    """Where a message carries its E2E header."""

    crc_byte: int  # the CRC's (first) payload byte
    counter_byte: int  # the counter lies within one byte,
    counter_bit: int  # from this bit (0 = least significant) up,
    counter_bits: int  # this wide


@dataclass(frozen=True)
class CheckParams:
    """The receive side's configuration, in AUTOSAR's terms.

    Profiles 1 and 2 (``legacy``): the check runs once per frame and once per cycle without one,
    and every run widens the allowed jump by one, from ``max_delta`` (MaxDeltaCounterInit)
    after each accepted frame; a wrong sequence keeps the last valid counter unless
    ``sync_counter`` (SyncCounterInit) asks for that many in-sequence frames, not applied, before
    trusting the new one; more than ``max_no_new_or_repeated`` (MaxNoNewOrRepeatedData) runs
    without new data start such a re-synchronisation as well.
    Profiles 5, 11 and custom: a jump up to ``max_delta`` (MaxDeltaCounter) is accepted, and
    the received counter becomes the reference whatever it was.
    """

    max_delta: int
    legacy: bool = False
    max_no_new_or_repeated: int = _P01_P02_COUNTER_CAP
    sync_counter: int = 0


@dataclass(frozen=True)
class Protection(ABC):
    """One message's E2E protection: how its frames are sealed and checked."""

    profile: str
    layout: Layout
    modulus: int  # counter values 0 .. modulus - 1, then 0
    check: CheckParams

    @property
    def crc_byte(self) -> int:
        return self.layout.crc_byte

    def counter(self, payload: bytes | bytearray) -> int:
        lay = self.layout
        return (payload[lay.counter_byte] >> lay.counter_bit) & ((1 << lay.counter_bits) - 1)

    def write_counter(self, payload: bytearray, counter: int) -> None:
        lay = self.layout
        mask = ((1 << lay.counter_bits) - 1) << lay.counter_bit
        k = lay.counter_byte
        payload[k] = (payload[k] & ~mask) | ((counter << lay.counter_bit) & mask)

    @property
    def counter_mask(self) -> int:
        """The counter's bits in the payload read as one little-endian integer."""
        lay = self.layout
        return ((1 << lay.counter_bits) - 1) << (8 * lay.counter_byte + lay.counter_bit)

    @cached_property
    def counter_words(self) -> tuple[int, ...]:
        """By counter value: the bits (in ``counter_mask``) a payload carries for ``close`` to
        seal it with that counter. A transmitter puts them in as it packs the payload."""
        lay = self.layout
        return tuple(self._written(c) << (8 * lay.counter_byte + lay.counter_bit) for c in range(self.modulus))

    def seal(self, payload: bytearray, counter: int) -> None:
        """Write ``counter`` (0 .. modulus - 1) and then the CRC into ``payload`` in place."""
        self.write_counter(payload, self._written(counter))
        self.close(payload)

    @abstractmethod
    def _written(self, counter: int) -> int:
        """The counter value that ``close`` turns into ``counter``."""

    @abstractmethod
    def close(self, payload: bytearray) -> None:
        """Seal a payload whose counter bits hold ``counter_words[c]``: with counter c, and its CRC."""

    @abstractmethod
    def valid(self, payload: bytes | bytearray) -> bool:
        """True if the CRC (and the counter's range, and a data ID nibble) check out."""


_LIBRARY = {  # autosar-e2e's protect and check of each standard profile
    "P01": (autosar.p01.e2e_p01_protect, autosar.p01.e2e_p01_check),
    "P02": (autosar.p02.e2e_p02_protect, autosar.p02.e2e_p02_check),
    "P05": (autosar.p05.e2e_p05_protect, autosar.p05.e2e_p05_check),
    "P11": (autosar.p11.e2e_p11_protect, autosar.p11.e2e_p11_check),
}


@dataclass(frozen=True)
class Standard(Protection):
    """Profile 1, 2, 5 or 11, sealed and checked by autosar-e2e."""

    data_id: int | bytes  # P02: the list of 16, one data ID per counter value
    mode: int | None = None  # autosar-e2e's E2E_P01_DATAID_* or E2E_P11_DATAID_*
    _protect: Callable = field(init=False, repr=False, compare=False)
    _check: Callable = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        # Only what differs from autosar-e2e's defaults (mode both, header at byte 0), bound
        # once: the library parses keywords slowly (one costs twice the call without), and
        # protect and check run for every frame.
        options = {"data_id_mode": self.mode} if self.mode else {}
        if self.layout.crc_byte:
            options["offset"] = self.layout.crc_byte
        protect, check = _LIBRARY[self.profile]
        if options:
            protect, check = partial(protect, **options), partial(check, **options)
        object.__setattr__(self, "_protect", protect)
        object.__setattr__(self, "_check", check)

    def _written(self, counter):
        # The counter goes in one behind, and the library's protect moves it on by one as it
        # seals: increment_counter=False, a keyword, would cost more than the seal.
        return (counter - 1) % self.modulus

    def close(self, payload):
        self._protect(payload, self.data_id)

    def valid(self, payload):
        # autosar-e2e takes writable buffers only; python-can's frames carry bytearrays.
        return self._check(payload if isinstance(payload, bytearray) else bytearray(payload), self.data_id)


@dataclass(frozen=True)
class CustomCrc:
    """A CRC-8, not reflected, and which of the data ID's bytes open the sum."""

    polynomial: int
    init: int
    xorout: int
    data_id_bytes: int  # 2: low then high byte; 1: low byte; 0: none

    def table(self) -> bytes:
        table = bytearray(256)
        for byte in range(256):
            crc = byte
            for _ in range(8):
                crc = ((crc << 1) ^ self.polynomial) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
            table[byte] = crc
        return bytes(table)


# The scheme of this project's matrix before profile 1 (see the module's docstring).
LEGACY_J1850 = CustomCrc(polynomial=0x1D, init=0xFF, xorout=0xFF, data_id_bytes=2)


@dataclass(frozen=True)
class Custom(Protection):
    data_id: int
    crc: CustomCrc
    _table: bytes = field(init=False, repr=False, compare=False)
    _start: int = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        table = self.crc.table()
        start = self.crc.init
        for byte in (self.data_id & 0xFF, self.data_id >> 8)[:self.crc.data_id_bytes]:
            start = table[start ^ byte]  # the data ID opens every sum: fold it in once
        object.__setattr__(self, "_table", table)
        object.__setattr__(self, "_start", start)

    def crc_of(self, payload: bytes | bytearray) -> int:
        """The CRC the frame must carry (its own CRC byte is left out of the sum)."""
        table, crc, k = self._table, self._start, self.layout.crc_byte
        for byte in payload[:k]:
            crc = table[crc ^ byte]
        for byte in payload[k + 1:]:
            crc = table[crc ^ byte]
        return crc ^ self.crc.xorout

    def _written(self, counter):
        return counter

    def close(self, payload):
        payload[self.layout.crc_byte] = self.crc_of(payload)

    def valid(self, payload):
        return payload[self.layout.crc_byte] == self.crc_of(payload) and self.counter(payload) < self.modulus


class Check:
    """The receive side's state for one message: AUTOSAR's E2E_PxxCheck, run once per frame."""

    __slots__ = ("params", "legacy", "modulus", "cycle", "valid", "counter_at", "t_run", "last", "max_delta",
                 "no_new", "sync")

    def __init__(self, protection: Protection, cycle_time: float | None = None):
        self.params = protection.check
        self.legacy = protection.check.legacy  # profiles 1 and 2: the runs of the check count
        self.modulus = protection.modulus
        self.cycle = cycle_time
        self.valid = protection.valid
        lay = protection.layout
        self.counter_at = (lay.counter_byte, lay.counter_bit, (1 << lay.counter_bits) - 1)
        self.reset()

    def reset(self) -> None:
        """As after AUTOSAR's CheckInit: the next frame is the first."""
        self.t_run: float | None = None
        self.last: int | None = None
        self.max_delta = 0
        self.no_new = 0
        self.sync = 0

    def frame(self, payload: bytes | bytearray, t: float) -> str:
        """The outcome of a frame of the right length that arrived at ``t``."""
        if self.legacy:
            # The check runs for this frame and, as a receiver calling E2E_PxxCheck every cycle
            # would have, once for each cycle that brought no frame before it (rounded): every
            # run widens the allowed jump by one, every run without new data counts.
            missed = 0
            if self.cycle and self.t_run is not None:
                gap = (t - self.t_run) / self.cycle - 0.5
                if gap >= 1.0:
                    missed = int(gap)
            self.t_run = t
            # Saturated at the cap with conditionals: min() costs more, and this runs per frame.
            max_delta, no_new = self.max_delta + missed + 1, self.no_new + missed
            self.max_delta = max_delta if max_delta < _P01_P02_COUNTER_CAP else _P01_P02_COUNTER_CAP
            self.no_new = no_new if no_new < _P01_P02_COUNTER_CAP else _P01_P02_COUNTER_CAP
        if not self.valid(payload):
            return CRC_ERROR
        # The CRC passed: judge the counter (here, not in a method of its own: this runs per frame).
        k, bit, mask = self.counter_at
        counter = (payload[k] >> bit) & mask
        p = self.params
        if self.last is None:
            if self.legacy:  # INITIAL: the first frame sets the reference and is applied
                self.last, self.max_delta = counter, p.max_delta
                return COUNTER_OK
            self.last = self.modulus - 1  # as CheckInit: a sender's first counter 0 is in sequence
        delta = (counter - self.last) % self.modulus
        if not self.legacy:
            self.last = counter
            if delta == 0:
                return COUNTER_REPEATED
            if delta == 1:
                return COUNTER_OK
            return COUNTER_SOME_LOST if delta <= p.max_delta else COUNTER_SKIPPED
        if delta == 0:
            self.no_new = min(self.no_new + 1, _P01_P02_COUNTER_CAP)
            return COUNTER_REPEATED
        if delta <= self.max_delta:
            self.last, self.max_delta = counter, p.max_delta
            if self.no_new > p.max_no_new_or_repeated:
                self.no_new, self.sync = 0, p.sync_counter
                return COUNTER_SYNC
            self.no_new = 0
            if self.sync > 0:
                self.sync -= 1
                return COUNTER_SYNC
            return COUNTER_OK if delta == 1 else COUNTER_SOME_LOST
        self.no_new, self.sync = 0, p.sync_counter
        if self.sync > 0:
            self.last, self.max_delta = counter, p.max_delta
        return COUNTER_SKIPPED
