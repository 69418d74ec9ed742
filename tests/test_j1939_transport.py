"""J1939-21 transport sessions, both ways, with their malformed cases: each one counted and
dropped, never raised. Frames are written out from J1939-21's layouts."""

import pytest

from epc_hil.j1939.transport import TP_CM, TP_DT, Transport

US, PEER = 0x8C, 0xF9
PGN = 0xFED8
MESSAGE = bytes(range(1, 21))  # 20 bytes: 3 packets


def cm(*data):
    return bytes(data)


def dt(k, payload=MESSAGE):
    return bytes([k]) + payload[7 * (k - 1):7 * k].ljust(7, b"\xff")


def bam(size=20, n=3):
    return cm(32, size & 0xFF, size >> 8, n, 0xFF, PGN & 0xFF, PGN >> 8, 0)


def rts(size=20, n=3, limit=0xFF):
    return cm(16, size & 0xFF, size >> 8, n, limit, PGN & 0xFF, PGN >> 8, 0)


@pytest.fixture
def tp():
    return Transport()


def test_bam_reassembled(tp):
    assert tp.receive(TP_CM, PEER, 0xFF, bam(), 0.0) is None
    assert tp.receive(TP_DT, PEER, 0xFF, dt(1), 0.05) is None
    assert tp.receive(TP_DT, PEER, 0xFF, dt(2), 0.10) is None
    assert tp.receive(TP_DT, PEER, 0xFF, dt(3), 0.15) == (PGN, PEER, MESSAGE)
    assert tp.counts["received"] == 1 and tp.poll(0.2) == []  # a BAM is never answered


@pytest.mark.parametrize("announce", [bam(20, 4), bam(20, 2), bam(8, 2), bam(1786, 255)])
def test_bam_whose_packet_count_does_not_fit_its_size_is_dropped(tp, announce):
    tp.receive(TP_CM, PEER, 0xFF, announce, 0.0)
    assert tp.receive(TP_DT, PEER, 0xFF, dt(1), 0.05) is None
    assert tp.counts["bad_announce"] == 1 and tp.counts["unexpected"] == 1 and tp.counts["received"] == 0


def test_bam_with_a_missing_packet_is_dropped(tp):
    tp.receive(TP_CM, PEER, 0xFF, bam(), 0.0)
    tp.receive(TP_DT, PEER, 0xFF, dt(1), 0.05)
    assert tp.receive(TP_DT, PEER, 0xFF, dt(3), 0.10) is None
    assert tp.counts["bad_sequence"] == 1
    # the next announcement starts afresh
    tp.receive(TP_CM, PEER, 0xFF, bam(), 1.0)
    for k in (1, 2):
        tp.receive(TP_DT, PEER, 0xFF, dt(k), 1.0 + 0.05 * k)
    assert tp.receive(TP_DT, PEER, 0xFF, dt(3), 1.15) == (PGN, PEER, MESSAGE)


def test_bam_that_stops_times_out_after_750_ms(tp):
    tp.receive(TP_CM, PEER, 0xFF, bam(), 0.0)
    tp.receive(TP_DT, PEER, 0xFF, dt(1), 0.05)
    tp.poll(0.80)
    assert tp.counts["timed_out"] == 0
    tp.poll(0.81)
    assert tp.counts["timed_out"] == 1
    assert tp.receive(TP_DT, PEER, 0xFF, dt(2), 0.82) is None and tp.counts["unexpected"] == 1


def test_cmdt_to_us_is_cleared_to_send_and_acknowledged(tp):
    tp.receive(TP_CM, PEER, US, rts(limit=2), 0.0)
    (cts,) = tp.poll(0.001)
    assert cts == (TP_CM, PEER, cm(17, 2, 1, 0xFF, 0xFF, 0xD8, 0xFE, 0))  # two packets, from 1
    tp.receive(TP_DT, PEER, US, dt(1), 0.01)
    tp.receive(TP_DT, PEER, US, dt(2), 0.02)
    (cts,) = tp.poll(0.021)
    assert cts == (TP_CM, PEER, cm(17, 1, 3, 0xFF, 0xFF, 0xD8, 0xFE, 0))
    assert tp.receive(TP_DT, PEER, US, dt(3), 0.03) == (PGN, PEER, MESSAGE)
    (eoma,) = tp.poll(0.031)
    assert eoma == (TP_CM, PEER, cm(19, 20, 0, 3, 0xFF, 0xD8, 0xFE, 0))


def test_cmdt_out_of_sequence_is_aborted(tp):
    tp.receive(TP_CM, PEER, US, rts(), 0.0)
    tp.poll(0.001)
    tp.receive(TP_DT, PEER, US, dt(2), 0.01)
    (abort,) = tp.poll(0.011)
    assert abort == (TP_CM, PEER, cm(255, 7, 0xFF, 0xFF, 0xFF, 0xD8, 0xFE, 0))
    assert tp.counts["bad_sequence"] == 1


def test_cmdt_whose_sender_goes_quiet_is_aborted_after_t2(tp):
    tp.receive(TP_CM, PEER, US, rts(), 0.0)
    tp.poll(0.001)
    assert tp.poll(1.25) == []
    (abort,) = tp.poll(1.26)
    assert abort[2][:2] == bytes([255, 3]) and tp.counts["timed_out"] == 1


def test_abort_from_the_peer_drops_the_session(tp):
    tp.receive(TP_CM, PEER, US, rts(), 0.0)
    tp.poll(0.001)
    tp.receive(TP_DT, PEER, US, dt(1), 0.01)
    tp.receive(TP_CM, PEER, US, cm(255, 1, 0xFF, 0xFF, 0xFF, 0xD8, 0xFE, 0), 0.02)
    assert tp.counts["aborted"] == 1 and tp.receive(TP_DT, PEER, US, dt(2), 0.03) is None
    assert tp.counts["unexpected"] == 1 and tp.poll(2.0) == []


def test_short_frames_are_counted_not_raised(tp):
    assert tp.receive(TP_CM, PEER, US, b"\x10\x14", 0.0) is None
    assert tp.receive(TP_DT, PEER, US, b"\x01", 0.0) is None
    assert tp.counts["bad_announce"] == 1 and tp.counts["bad_sequence"] == 1


def test_send_by_cmdt_follows_the_cts_and_aborts_on_silence(tp):
    assert tp.send(PGN, MESSAGE, PEER, 0.0)
    (rts_,) = tp.poll(0.0)
    assert rts_ == (TP_CM, PEER, rts())
    assert not tp.send(PGN, MESSAGE, PEER, 0.0)  # one session per destination
    tp.receive(TP_CM, PEER, US, cm(17, 2, 2, 0xFF, 0xFF, 0xD8, 0xFE, 0), 0.01)
    assert tp.poll(0.011) == [(TP_DT, PEER, dt(2)), (TP_DT, PEER, dt(3))]
    tp.receive(TP_CM, PEER, US, cm(17, 0, 1, 0xFF, 0xFF, 0xD8, 0xFE, 0), 0.02)  # hold on
    assert tp.poll(1.07) == []
    (abort,) = tp.poll(1.071)  # T4 over
    assert abort == (TP_CM, PEER, cm(255, 3, 0xFF, 0xFF, 0xFF, 0xD8, 0xFE, 0))


def test_bam_sent_with_its_spacing(tp):
    tp.send(PGN, MESSAGE, 0xFF, 0.0)
    sent = [(round(k * 0.001, 3), f) for k in range(200) for f in tp.poll(k * 0.001)]
    assert [t for t, _ in sent] == [0.0, 0.05, 0.1, 0.15]
    assert sent[0][1] == (TP_CM, 0xFF, bam()) and [f for _, f in sent[1:]] == [(TP_DT, 0xFF, dt(k)) for k in (1, 2, 3)]
    assert tp.counts["broadcast"] == 1 and not tp.busy


def test_bam_spacing_outside_the_standard_is_refused():
    with pytest.raises(ValueError, match="50..200 ms"):
        Transport(bam_spacing=0.01)
