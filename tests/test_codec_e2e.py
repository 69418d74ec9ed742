"""The E2E profiles against the standard's published examples and against implementations
the codec does not use: crccheck (CRC-8/SAE-J1850, chained as the specification says) for
profiles 1 and 11, cantools' own profile 2 and 5 for those, and a bitwise CRC for custom.

The examples are those of the AUTOSAR E2E Protocol Specification (PRS_E2EProtocol, "protocol
examples" of each profile): eight bytes, data ID 0x123 (profile 5: 0x1234), counter 0 and 1.
"""

import random

import pytest
from cantools.autosar import end_to_end as cantools_e2e
from crccheck.crc import Crc8SaeJ1850

from epc_hil.codec.e2e import (COUNTER_OK, COUNTER_REPEATED, COUNTER_SKIPPED, COUNTER_SOME_LOST, COUNTER_SYNC,
                               DATA_ID_MODES, LEGACY_J1850, Check, CheckParams, Custom, CustomCrc, Layout,
                               Standard)
from j1850 import crc8, crc8_j1850, p01_crc

HEADER_AT_0 = Layout(crc_byte=0, counter_byte=1, counter_bit=0, counter_bits=4)
LEGACY = CheckParams(max_delta=1, legacy=True)
NEWER = CheckParams(max_delta=2)


def p01(data_id=0x123, mode="both", check=LEGACY, crc_byte=0):
    layout = Layout(crc_byte, crc_byte + 1, 0, 4)
    return Standard("P01", layout, 15, check, data_id, DATA_ID_MODES["P01"][mode])


def p11(data_id=0x123, mode="both"):
    return Standard("P11", HEADER_AT_0, 15, NEWER, data_id, DATA_ID_MODES["P11"][mode])


def sealed(protection, counter, payload=bytes(8)) -> bytes:
    data = bytearray(payload)
    protection.seal(data, counter)
    return bytes(data)


@pytest.mark.parametrize("mode, first, second", [
    ("both", "cc00", "9101"), ("alt", "ce00", "0201"), ("low", "ce00", "9301"), ("nibble", "2a10", "7711"),
])
def test_profile_1_reproduces_the_specifications_examples(mode, first, second):
    p = p01(mode=mode)
    assert sealed(p, 0).hex() == first + "00" * 6
    assert sealed(p, 1).hex() == second + "00" * 6
    assert p.valid(sealed(p, 1)) and not p.valid(bytes.fromhex(first + "00" * 6)[:1] + b"\x01" + bytes(6))


@pytest.mark.parametrize("mode, first, second", [("both", "cc00", "9101"), ("nibble", "2a10", "7711")])
def test_profile_11_reproduces_the_specifications_examples_which_equal_profile_1s(mode, first, second):
    p = p11(mode=mode)
    assert sealed(p, 0).hex() == first + "00" * 6 and sealed(p, 1).hex() == second + "00" * 6


def test_profile_2_and_5_reproduce_the_specifications_examples():
    zeros = Standard("P02", HEADER_AT_0, 16, LEGACY, bytes(16))
    assert sealed(zeros, 1).hex() == "4501" + "00" * 6
    counting = Standard("P02", HEADER_AT_0, 16, LEGACY, bytes(range(16)))
    assert sealed(counting, 1, bytes(range(8))).hex() == "6101020304050607"
    assert sealed(counting, 2, bytes(range(8))).hex() == "bc02020304050607"
    short = Standard("P05", Layout(0, 2, 0, 8), 256, NEWER, 0x1234)
    assert sealed(short, 0).hex() == "1cca" + "00" * 6 and sealed(short, 1).hex() == "cf8d01" + "00" * 5
    long = Standard("P05", Layout(8, 10, 0, 8), 256, NEWER, 0x1234)
    assert sealed(long, 0, bytes(16)).hex() == "00" * 8 + "2891" + "00" * 6
    assert sealed(long, 1, bytes(16)).hex() == "00" * 8 + "fbd601" + "00" * 5


def _spec_p01(data_id: int, payload: bytes, mode: str, counter: int, crc_byte: int) -> int:
    """Profile 1 from the specification, on crccheck's CRC-8/SAE-J1850: each Crc_CalculateCRC8
    call continues from the last result XOR 0xFF, the first from 0xFF XOR 0xFF."""
    lo, hi = data_id & 0xFF, data_id >> 8
    ids = {"both": [lo, hi], "low": [lo], "alt": [hi if counter % 2 else lo], "nibble": [lo, 0]}[mode]
    crc = 0xFF
    for part in (bytes(ids), payload[:crc_byte] + payload[crc_byte + 1:]):
        crc = Crc8SaeJ1850.calc(part, initvalue=crc ^ 0xFF)
    return crc ^ 0xFF


@pytest.mark.parametrize("mode", ["both", "alt", "low", "nibble"])
def test_profile_1_agrees_with_the_specification_reckoned_on_crccheck(mode):
    rng = random.Random(11)
    for _ in range(300):
        crc_byte = rng.randrange(6)
        data_id = rng.randrange(0x1000 if mode == "nibble" else 0x10000)
        counter = rng.randrange(15)
        p = p01(data_id, mode, crc_byte=crc_byte)
        data = sealed(p, counter, bytes(rng.randrange(256) for _ in range(8)))
        assert data[crc_byte] == _spec_p01(data_id, data, mode, counter, crc_byte)
        assert p.counter(data) == counter and p.valid(data)
        if mode == "nibble":
            assert data[crc_byte + 1] >> 4 == data_id >> 8
        p11_data = sealed(p11(data_id, mode), counter, data) if mode in ("both", "nibble") and crc_byte == 0 else None
        assert p11_data is None or p11_data == data


def test_profile_1_refuses_counter_15_and_a_wrong_nibble():
    p = p01(mode="nibble")
    data = bytearray(sealed(p, 3))
    data[1] = (data[1] & 0xF0) | 15
    data[0] = _spec_p01(0x123, data, "nibble", 15, 0)
    assert not p.valid(data)  # the CRC is right, the counter is not one of 0..14
    data = bytearray(sealed(p, 3))
    data[1] ^= 0x30
    data[0] = _spec_p01(0x123, data, "nibble", 3, 0)
    assert not p.valid(data)  # the CRC is right, the data ID nibble is not


def test_profile_2_and_5_agree_with_cantools_own():
    rng = random.Random(12)
    for _ in range(300):
        ids = bytes(rng.randrange(256) for _ in range(16))
        p2 = Standard("P02", HEADER_AT_0, 16, LEGACY, ids)
        data = sealed(p2, rng.randrange(16), bytes(rng.randrange(256) for _ in range(8)))
        assert cantools_e2e.check_profile2_crc(data, ids[data[1] & 0xF]) and p2.valid(data)
        data_id = rng.randrange(0x10000)
        p5 = Standard("P05", Layout(0, 2, 0, 8), 256, NEWER, data_id)
        data = sealed(p5, rng.randrange(256), bytes(rng.randrange(256) for _ in range(8)))
        assert cantools_e2e.check_profile5_crc(data, data_id) and p5.valid(data)
        assert p5.counter(data) == data[2]


def test_the_projects_former_scheme_is_a_custom_instance_and_is_not_profile_1():
    legacy = Custom("custom", HEADER_AT_0, 16, CheckParams(max_delta=1), 0x123, LEGACY_J1850)
    assert crc8_j1850(b"123456789") == 0x4B  # the reveng catalogue's check value
    data = sealed(legacy, 0)
    assert data[0] == crc8_j1850(bytes([0x23, 0x01]) + data[1:]) == 0xB0
    assert sealed(p01(), 0)[0] == p01_crc(0x123, bytes(8)) == 0xCC  # what E2E_P01Protect gives
    assert legacy.valid(sealed(legacy, 15)) and not p01().valid(sealed(legacy, 0))


@pytest.mark.parametrize("polynomial, init, xorout, data_id_bytes", [
    (0x1D, 0xFF, 0xFF, 2), (0x2F, 0xFF, 0xFF, 1), (0x07, 0x00, 0x55, 0), (0x31, 0x12, 0x00, 2),
])
def test_custom_crc_agrees_with_the_bitwise_definition(polynomial, init, xorout, data_id_bytes):
    rng = random.Random(polynomial)
    for _ in range(100):
        data_id, crc_byte = rng.randrange(0x10000), rng.randrange(8)
        layout = Layout(crc_byte, (crc_byte + 1) % 8, 4, 3)
        p = Custom("custom", layout, 8, NEWER, data_id, CustomCrc(polynomial, init, xorout, data_id_bytes))
        data = sealed(p, rng.randrange(8), bytes(rng.randrange(256) for _ in range(8)))
        prefix = bytes([data_id & 0xFF, data_id >> 8][:data_id_bytes])
        assert data[crc_byte] == crc8(prefix + data[:crc_byte] + data[crc_byte + 1:], polynomial, init, xorout)
        assert p.valid(data)


def judged(protection, counters, gaps=None):
    """Outcomes of frames carrying ``counters``; ``gaps[k]`` cycles without a frame before frame k."""
    check, out, t = Check(protection, cycle_time=0.01), [], 0.0
    for k, counter in enumerate(counters):
        t += 0.01 * (1 + (gaps or {}).get(k, 0))
        out.append(check.frame(sealed(protection, counter), t))
    return out


def test_profile_1_accepts_the_jumps_max_delta_counter_init_allows_as_the_specification_explains():
    # "if the receiver gets Data with counter 1 and MaxDeltaCounterInit is 1, then at the next
    # reception the receiver can accept Counters with values 2 and 3, but not 4"
    assert judged(p01(), [1, 2]) == [COUNTER_OK, COUNTER_OK]
    assert judged(p01(), [1, 3]) == [COUNTER_OK, COUNTER_SOME_LOST]
    assert judged(p01(), [1, 4]) == [COUNTER_OK, COUNTER_SKIPPED]
    assert judged(p01(), [13, 14, 0, 1]) == [COUNTER_OK] * 4  # 14 wraps to 0
    assert judged(p01(), [5, 5]) == [COUNTER_OK, COUNTER_REPEATED]


def test_profile_1_keeps_its_reference_after_a_wrong_sequence_unless_a_sync_counter_is_set():
    # SyncCounterInit 0: the reference stays 1 while the allowed jump widens by one per frame,
    # so 6, 7 and 8 (5, 6 and 7 on) stay wrong against allowed jumps of 2, 3 and 4.
    plain = judged(p01(), [1, 6, 7, 8])
    assert plain == [COUNTER_OK, COUNTER_SKIPPED, COUNTER_SKIPPED, COUNTER_SKIPPED]
    synced = p01(check=CheckParams(max_delta=1, legacy=True, sync_counter=2))
    assert judged(synced, [1, 6, 7, 8, 9]) == [COUNTER_OK, COUNTER_SKIPPED, COUNTER_SYNC, COUNTER_SYNC, COUNTER_OK]


def test_profile_1_widens_the_allowed_jump_by_each_cycle_without_a_frame_and_resynchronises_after_silence():
    # Three cycles without a frame: counter 1 -> 6 is five on, within 1 + 1 + 3.
    assert judged(p01(), [1, 6], gaps={1: 3}) == [COUNTER_OK, COUNTER_SOME_LOST]
    quiet = p01(check=CheckParams(max_delta=1, legacy=True, max_no_new_or_repeated=2, sync_counter=1))
    assert judged(quiet, [1, 2, 3, 4], gaps={1: 3}) == [COUNTER_OK, COUNTER_SYNC, COUNTER_SYNC, COUNTER_OK]
    assert judged(quiet, [1, 2, 3], gaps={1: 2}) == [COUNTER_OK, COUNTER_OK, COUNTER_OK]  # 2 runs are allowed


def test_newer_profiles_take_any_counter_as_reference_and_start_from_counter_0():
    assert judged(p11(), [0, 1, 3, 6, 7, 7, 8]) == [COUNTER_OK, COUNTER_OK, COUNTER_SOME_LOST, COUNTER_SKIPPED,
                                                    COUNTER_OK, COUNTER_REPEATED, COUNTER_OK]
    assert judged(p11(), [5, 6]) == [COUNTER_SKIPPED, COUNTER_OK]  # not in sequence with CheckInit's 14
    assert judged(p11(), [14, 0]) == [COUNTER_REPEATED, COUNTER_OK]
