import random

import pytest

from epc_hil.codec.e2e import COUNTER_OK, COUNTER_REPEATED, COUNTER_SKIPPED, Protection, crc8_j1850
from j1850 import crc8_j1850 as bitwise_crc8_j1850


def test_crc8_j1850_check_value_of_123456789_is_0x4b():
    assert crc8_j1850(b"123456789") == 0x4B


def test_crc8_j1850_table_agrees_with_bitwise_definition():
    rng = random.Random(1)
    for _ in range(500):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(12)))
        assert crc8_j1850(data) == bitwise_crc8_j1850(data)


def test_frame_crc_covers_data_id_low_then_high_byte_and_every_byte_but_its_own():
    p = Protection(data_id=0xFF10, crc_byte=0, counter_byte=1, counter_bit=0, counter_bits=4)
    payload = bytearray(b"\x00\x05\x10\x20\x30\x40\x50\x60")
    assert p.crc(payload) == bitwise_crc8_j1850(bytes([0x10, 0xFF]) + payload[1:])
    payload[0] = 0xAA  # the CRC byte itself is not summed
    assert p.crc(payload) == bitwise_crc8_j1850(bytes([0x10, 0xFF]) + payload[1:])
    other = Protection(data_id=0xFF20, crc_byte=0, counter_byte=1, counter_bit=0, counter_bits=4)
    assert other.crc(payload) != p.crc(payload)


def test_seal_writes_counter_in_its_bits_only_and_a_matching_crc():
    p = Protection(data_id=0x1234, crc_byte=7, counter_byte=0, counter_bit=4, counter_bits=4)
    payload = bytearray(b"\x0b\x01\x02\x03\x04\x05\x06\x00")
    p.seal(payload, 0x1C)  # wraps modulo 16
    assert payload[0] == 0xCB
    assert p.counter(payload) == 0xC
    assert payload[7] == p.crc(payload)


@pytest.mark.parametrize("last, new, verdict", [
    (None, 9, COUNTER_OK), (3, 4, COUNTER_OK), (15, 0, COUNTER_OK),
    (4, 4, COUNTER_REPEATED), (4, 6, COUNTER_SKIPPED), (4, 3, COUNTER_SKIPPED),
])
def test_counter_must_advance_by_exactly_one_modulo_its_range(last, new, verdict):
    p = Protection(data_id=0, crc_byte=0, counter_byte=1, counter_bit=0, counter_bits=4)
    assert p.check_counter(new, last) == verdict
