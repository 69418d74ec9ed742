"""The J1939 node alone, frame by frame on a hand-driven clock: NAME, address claim and
contention (J1939-81), requests and acknowledgements (J1939-21), DM1/DM2/DM3/DM11 (J1939-73).
Expected frames are written out from the standards' layouts, not from the code's helpers."""

import can
import pytest

from epc_hil.j1939.dtc import Dtc, DtcTable, Rule
from epc_hil.j1939.name import Name
from epc_hil.j1939.node import J1939Node, NodeConfig

EPC, TCU = 0x8C, 0x03
NAME = Name(identity_number=0x0EC1, function=49)
FAULTS_SL = [("valve.coil_open", {"valve": "sl"})]
FAULTS_TWO = FAULTS_SL + [("valve.coil_open", {"valve": "be"})]


def table():
    rule = lambda valve, spn: Rule("valve.coil_open", {"valve": valve}, None, Dtc(spn, 5), "amber", "")
    return DtcTable((rule("sl", 520200), rule("be", 520203)))


def node(name=NAME, address=EPC, **kw):
    return J1939Node(NodeConfig(name, address, dtc_table=table(), diagnoses=True, **kw))


def frame(can_id, data):
    return can.Message(arbitration_id=can_id, is_extended_id=True, data=bytes(data))


def request(pgn, destination=0xFF, source=TCU):
    return frame(0x18EA0000 | destination << 8 | source, pgn.to_bytes(3, "little"))


def claim_from(address, name: Name):
    return frame(0x18EEFF00 | address, name.data)


def run(the_node, periods, start=0.0, faults=()):
    """Drive ``the_node`` for ``periods`` of 1 ms from ``start``; every frame sent, with its time."""
    out = []
    for k in range(periods):
        t = start + k * 1e-3
        out += [(t, f) for f in the_node.frames_due(t, faults)]
    return out


@pytest.fixture
def n():
    return node()


def test_name_packs_every_field_where_j1939_81_puts_it():
    name = Name(identity_number=0x1ABCDE, manufacturer_code=0x5A5, ecu_instance=5, function_instance=19,
                function=0x96, vehicle_system=0x55, vehicle_system_instance=9, industry_group=6,
                arbitrary_address_capable=True)
    v = name.value
    assert v & 0x1FFFFF == 0x1ABCDE and (v >> 21) & 0x7FF == 0x5A5 and (v >> 32) & 7 == 5
    assert (v >> 35) & 0x1F == 19 and (v >> 40) & 0xFF == 0x96 and (v >> 48) & 1 == 0
    assert (v >> 49) & 0x7F == 0x55 and (v >> 56) & 0xF == 9 and (v >> 60) & 7 == 6 and v >> 63 == 1
    assert name.data == v.to_bytes(8, "little") and Name.from_data(name.data) == name


@pytest.mark.parametrize("field, value", [("identity_number", 1 << 21), ("manufacturer_code", 2048),
                                          ("ecu_instance", 8), ("function", 256), ("industry_group", -1),
                                          ("arbitrary_address_capable", 1), ("vehicle_system", 1.5)])
def test_name_field_out_of_range_is_refused(field, value):
    with pytest.raises(ValueError, match=field):
        Name(**{field: value})


def test_address_claim_is_the_first_frame_and_the_application_waits_250_ms(n):
    sent = run(n, 300)
    t0, first = sent[0]
    assert t0 == 0.0 and first.arbitration_id == 0x18EEFF8C and bytes(first.data) == NAME.data
    assert not n.may_transmit(0.2495) and n.may_transmit(0.250)
    # DM1 (no DTC: lamps off, all-zero DTC) once the hold-off is over
    (t1, dm1), = [(t, f) for t, f in sent if f.arbitration_id == 0x18FECA8C]
    assert t1 == pytest.approx(0.250) and bytes(dm1.data) == bytes.fromhex("00FF00000000FFFF")


def test_a_preferred_address_below_128_may_send_at_once():
    assert J1939Node(NodeConfig(NAME, TCU)).may_transmit(0.0) is False  # not claimed yet
    tcu = J1939Node(NodeConfig(NAME, TCU))
    tcu.frames_due(0.0)
    assert tcu.may_transmit(0.0)


@pytest.mark.parametrize("destination", [0xFF, EPC])
def test_request_for_address_claimed_is_answered_in_the_next_period(n, destination):
    run(n, 300)
    assert n.receive(request(0xEE00, destination), 0.5)
    (reply,) = n.frames_due(0.501)
    assert reply.arbitration_id == 0x18EEFF8C and bytes(reply.data) == NAME.data


def test_request_to_another_address_is_not_answered(n):
    run(n, 300)
    assert n.receive(request(0xEE00, 0x42), 0.5)
    assert n.frames_due(0.501) == []


def test_contention_won_by_the_lower_name_defends_the_address(n):
    run(n, 10)
    stronger = NAME.value + 1  # numerically greater: lower priority
    n.receive(claim_from(EPC, Name.from_value(stronger)), 0.01)
    (reply,) = n.frames_due(0.011)
    assert reply.arbitration_id == 0x18EEFF8C and n.address == EPC and n.counts["contentions_won"] == 1


def test_contention_lost_without_arbitrary_address_says_cannot_claim_and_goes_silent(n):
    run(n, 300)
    n.receive(claim_from(EPC, Name(identity_number=1, function=49)), 0.3)  # a smaller NAME
    (cannot,) = n.frames_due(0.301)
    assert cannot.arbitration_id == 0x18EEFFFE and bytes(cannot.data) == NAME.data
    assert not n.may_transmit(0.4) and run(n, 2000, start=0.302) == []
    # a request for address claimed gets Cannot Claim again, after a delay of at most 153 ms
    n.receive(request(0xEE00), 2.5)
    answers = run(n, 200, start=2.5)
    assert len(answers) == 1 and answers[0][1].arbitration_id == 0x18EEFFFE and answers[0][0] - 2.5 <= 0.153


def test_contention_lost_with_arbitrary_address_claims_the_next_free_one_of_the_range():
    n = node(Name(identity_number=0x0EC1, function=49, arbitrary_address_capable=True), address_range=(0x8C, 0x8F))
    run(n, 300)
    n.receive(claim_from(0x8D, Name(identity_number=7)), 0.3)  # someone already at 0x8D
    n.receive(claim_from(EPC, Name(identity_number=1)), 0.31)
    (moved,) = n.frames_due(0.311)
    assert moved.arbitration_id == 0x18EEFF8E and n.address == 0x8E
    assert not n.may_transmit(0.31 + 0.2499) and n.may_transmit(0.31 + 0.25)  # from the loss


def test_nack_for_an_unsupported_pgn_requested_to_us_none_for_a_global_request(n):
    run(n, 300)
    n.receive(request(0xFEE5, 0xFF), 0.4)  # engine hours, globally: no answer
    assert n.frames_due(0.401) == []
    n.receive(request(0xFEE5, EPC), 0.5)
    (nack,) = n.frames_due(0.501)
    assert nack.arbitration_id == 0x18E8FF8C and bytes(nack.data) == bytes([1, 0xFF, 0xFF, 0xFF, TCU, 0xE5, 0xFE, 0x00])


def test_a_request_for_a_pgn_of_the_owner_is_handed_to_it_global_or_to_us_never_nacked():
    n = J1939Node(NodeConfig(NAME, EPC), answers=frozenset({0xFF20, 0xFF23}))
    run(n, 100)
    n.receive(request(0xFF23, EPC), 0.1)  # in the hold-off: kept
    run(n, 149, start=0.1)
    assert n.pop_asked() == []
    assert n.frames_due(0.25) == [] and n.pop_asked() == [0xFF23]  # the frame is the owner's to send
    n.receive(request(0xFF20, EPC), 0.3)
    n.receive(request(0xFF20, 0xFF), 0.3)  # the same PGN again within the period: one answer
    n.receive(request(0xFF23, 0xFF), 0.3)
    n.receive(request(0xFF21, EPC), 0.3)  # not the owner's: NACKed
    assert n.pop_asked() == [0xFF20, 0xFF23] and n.pop_asked() == []
    (nack,) = n.frames_due(0.301)
    assert bytes(nack.data) == bytes([1, 0xFF, 0xFF, 0xFF, TCU, 0x21, 0xFF, 0x00])
    assert n.counts["answered"] == 4 and n.counts["nacks"] == 1


def test_requests_heard_in_the_hold_off_are_answered_when_it_ends_once_each(n):
    """J1939-81 lets nothing but the claim out for 250 ms; a request heard then is answered
    after, within the 1.25 s its requester waits, instead of being lost."""
    run(n, 100)
    for t in (0.10, 0.12):  # the same request twice: one answer
        n.receive(request(0xFEE5, EPC), t)
    n.receive(request(0xFED3, EPC), 0.15)  # DM3: acknowledged
    n.receive(request(0xFEE5, 0xFF), 0.16)  # global, unsupported: never NACKed
    sent = [(t, f) for t, f in run(n, 200, start=0.1) if f.arbitration_id == 0x18E8FF8C]
    assert [(round(t, 3), bytes(f.data)) for t, f in sent] == [
        (0.25, bytes([1, 0xFF, 0xFF, 0xFF, TCU, 0xE5, 0xFE, 0x00])),
        (0.25, bytes([0, 0xFF, 0xFF, 0xFF, TCU, 0xD3, 0xFE, 0x00]))]
    assert n.counts["requests"] == 4 and n.counts["nacks"] == 1


def test_requests_to_an_address_lost_in_the_hold_off_are_not_answered():
    n = node(Name(identity_number=0x0EC1, function=49, arbitrary_address_capable=True), address_range=(0x8C, 0x8F))
    run(n, 100)
    n.receive(request(0xFEE5, EPC), 0.1)
    n.receive(claim_from(EPC, Name(identity_number=1)), 0.11)  # moves to 0x8D, hold-off anew
    assert [f for _, f in run(n, 500, start=0.11) if f.arbitration_id & 0xFFFF00 == 0xE8FF00] == []


def test_dm1_every_second_and_at_once_on_a_change(n):
    sent = [(t, f) for t, f in run(n, 2600) if f.arbitration_id == 0x18FECA8C]
    assert [round(t, 3) for t, _ in sent] == [0.25, 1.25, 2.25]
    change = run(n, 1, start=2.6, faults=FAULTS_SL)
    (t, dm1), = change
    # amber lamp (bits 3..2 = 01), no flash, SPN 520200 = 0x7F008, FMI 5, occurrence count 1
    assert bytes(dm1.data) == bytes([0x04, 0xFF, 0x08, 0xF0, 0xE5, 0x01, 0xFF, 0xFF])
    assert n.dm1_sent == {Dtc(520200, 5)}
    later = [round(t, 3) for t, f in run(n, 1200, start=2.601, faults=FAULTS_SL)]
    assert later == [3.6]


def test_the_dtc_table_is_read_when_the_active_faults_change_not_every_period(n, monkeypatch):
    """The rules read the faults' kinds and parameters, nothing live: one reading per change,
    and an equal list (or one changed in place) is told by its contents, not by its identity."""
    reads = []
    raised = DtcTable.raised
    monkeypatch.setattr(DtcTable, "raised", lambda self, faults: reads.append(list(faults)) or raised(self, faults))
    run(n, 300)
    assert reads == []  # no fault, nothing to read
    faults = list(FAULTS_SL)
    dm1 = [f for _, f in run(n, 1000, start=0.3, faults=faults) if f.arbitration_id == 0x18FECA8C]
    dm1 += [f for _, f in run(n, 100, start=1.3, faults=list(FAULTS_SL)) if f.arbitration_id == 0x18FECA8C]
    assert reads == [FAULTS_SL] and [f.data[2:6] for f in dm1] == [bytes([0x08, 0xF0, 0xE5, 0x01])] * 2
    faults.append(FAULTS_TWO[1])  # the same list, one more fault
    run(n, 100, start=1.4, faults=faults)
    assert reads == [FAULTS_SL, FAULTS_TWO] and n.memory.active.keys() == {Dtc(520200, 5), Dtc(520203, 5)}
    run(n, 100, start=1.5)  # all cleared
    assert reads == [FAULTS_SL, FAULTS_TWO, []] and n.memory.active == {}
    assert n.memory.previous.keys() == {Dtc(520200, 5), Dtc(520203, 5)}


def test_two_dtcs_go_by_bam_with_packets_50_ms_apart(n):
    run(n, 300)
    sent = run(n, 400, start=0.3, faults=FAULTS_TWO)
    cm = [(t, f) for t, f in sent if f.arbitration_id == 0x1CECFF8C]
    dt = [(t, f) for t, f in sent if f.arbitration_id == 0x1CEBFF8C]
    # 10 bytes in 2 packets, PGN 0xFECA
    assert [bytes(f.data) for _, f in cm] == [bytes([32, 10, 0, 2, 0xFF, 0xCA, 0xFE, 0x00])]
    times = [cm[0][0]] + [t for t, _ in dt]
    assert [round(b - a, 4) for a, b in zip(times, times[1:])] == [0.05, 0.05]
    payload = b"".join(bytes(f.data[1:]) for _, f in dt)[:10]
    assert [f.data[0] for _, f in dt] == [1, 2]
    assert payload == bytes([0x04, 0xFF, 0x08, 0xF0, 0xE5, 0x01, 0x0B, 0xF0, 0xE5, 0x01])


def test_dm1_requested_to_us_with_two_dtcs_goes_by_cmdt(n):
    run(n, 300)
    run(n, 400, start=0.3, faults=FAULTS_TWO)  # the BAM is through
    n.receive(request(0xFECA, EPC), 1.0)
    (rts,) = n.frames_due(1.001, FAULTS_TWO)
    assert rts.arbitration_id == 0x1CEC038C and bytes(rts.data) == bytes([16, 10, 0, 2, 0xFF, 0xCA, 0xFE, 0])
    n.receive(frame(0x1CEC8C03, [17, 2, 1, 0xFF, 0xFF, 0xCA, 0xFE, 0]), 1.01)
    packets = n.frames_due(1.011, FAULTS_TWO)
    assert [p.arbitration_id for p in packets] == [0x1CEB038C] * 2 and [p.data[0] for p in packets] == [1, 2]
    n.receive(frame(0x1CEC8C03, [19, 10, 0, 2, 0xFF, 0xCA, 0xFE, 0]), 1.02)
    assert n.transport.counts["delivered"] == 1 and n.transport.counts["broadcast"] == 1


def test_dm2_holds_the_previously_active_dtc_dm3_clears_it_with_an_ack(n):
    run(n, 300)
    run(n, 10, start=0.3, faults=FAULTS_SL)
    run(n, 10, start=0.4)  # cleared: previously active now
    n.receive(request(0xFECB, EPC), 0.5)
    (dm2,) = n.frames_due(0.501)
    assert dm2.arbitration_id == 0x18FECB8C and bytes(dm2.data[2:6]) == bytes([0x08, 0xF0, 0xE5, 0x01])
    n.receive(request(0xFECC, EPC), 0.6)
    (ack,) = n.frames_due(0.601)
    assert bytes(ack.data) == bytes([0, 0xFF, 0xFF, 0xFF, TCU, 0xCC, 0xFE, 0x00])
    n.receive(request(0xFECB, EPC), 0.7)
    (dm2,) = n.frames_due(0.701)
    assert bytes(dm2.data[2:6]) == bytes(4)


def test_occurrence_count_counts_activations_and_dm11_clears_it(n):
    run(n, 300)
    for k in range(3):
        run(n, 10, start=0.3 + 0.1 * k, faults=FAULTS_SL)
        run(n, 10, start=0.35 + 0.1 * k)
    (dm1,) = [f for _, f in run(n, 1, start=0.7, faults=FAULTS_SL)]
    assert dm1.data[5] == 4  # the fourth activation
    n.receive(request(0xFED3, EPC), 0.8)
    frames = n.frames_due(0.801, FAULTS_SL)
    ack = [f for f in frames if f.arbitration_id == 0x18E8FF8C]
    dm1 = [f for f in frames if f.arbitration_id == 0x18FECA8C]
    assert bytes(ack[0].data[:1]) == b"\x00" and dm1[0].data[5] == 1  # still there, counted anew


def test_power_cycle_is_silent_then_claims_again(n):
    run(n, 300)
    n.power_cycle(1.0)
    n.receive(request(0xEE00), 1.05)  # deaf while it boots
    sent = run(n, 500, start=1.0)
    assert sent[0][0] == pytest.approx(1.1) and sent[0][1].arbitration_id == 0x18EEFF8C
    assert not n.may_transmit(1.3499) and n.may_transmit(1.35)


def test_commanded_address_moves_the_node(n):
    run(n, 300)
    data = NAME.data + bytes([0x90])
    # J1939-81: 9 bytes, so by the transport: a BAM from the tool at 0xF9
    n.receive(frame(0x1CECFFF9, [32, 9, 0, 2, 0xFF, 0xD8, 0xFE, 0]), 0.4)
    n.receive(frame(0x1CEBFFF9, [1, *data[:7]]), 0.45)
    n.receive(frame(0x1CEBFFF9, [2, *data[7:], 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]), 0.5)
    (claim,) = n.frames_due(0.501)
    assert claim.arbitration_id == 0x18EEFF90 and n.address == 0x90
    assert n.counts["commanded_address"] == 1


def test_commanded_address_for_another_name_is_ignored(n):
    run(n, 300)
    data = Name(identity_number=99).data + bytes([0x90])
    n.receive(frame(0x1CECFFF9, [32, 9, 0, 2, 0xFF, 0xD8, 0xFE, 0]), 0.4)
    n.receive(frame(0x1CEBFFF9, [1, *data[:7]]), 0.45)
    n.receive(frame(0x1CEBFFF9, [2, *data[7:], 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]), 0.5)
    assert n.frames_due(0.501) == [] and n.address == EPC


def test_application_frames_are_not_consumed(n):
    assert not n.receive(frame(0x0CFF1003, bytes(8)), 0.0)
    assert not n.receive(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False), 0.0)


def test_a_change_right_after_a_dm1_waits_100_ms_so_dm1_cannot_flood_the_bus(n):
    run(n, 400)  # the first DM1 at 0.25
    sent = run(n, 50, start=0.4, faults=FAULTS_SL)  # a change at 0.4: goes at once
    sent += run(n, 100, start=0.45)  # cleared at 0.45: waits to 0.5
    dm1 = [t for t, f in sent if f.arbitration_id == 0x18FECA8C]
    assert [round(t, 3) for t in dm1] == [0.4, 0.5]


def test_bams_back_to_back_keep_their_spacing_between_sessions(n):
    run(n, 300)
    sent = run(n, 1000, start=0.3, faults=FAULTS_TWO)
    n.receive(request(0xFECA), 1.3)  # a global request: DM1 again by BAM, right after
    sent += run(n, 400, start=1.3, faults=FAULTS_TWO)
    times = [t for t, f in sent if f.arbitration_id in (0x1CECFF8C, 0x1CEBFF8C)]
    assert min(b - a for a, b in zip(times, times[1:])) >= 0.05 - 1e-9
