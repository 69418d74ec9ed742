import cantools

from epc_hil.codec.busload import bus_load, frame_bits, j1939_intervals
from epc_hil.codec.database import DEFAULT_DBC


def test_worst_case_frame_is_160_bits_extended_and_135_standard_with_8_bytes():
    assert frame_bits(8, extended=True) == 160
    assert frame_bits(8, extended=False) == 135
    assert frame_bits(0, extended=True) == 80


def test_default_matrix_worst_case_bus_load_is_under_40_percent_at_500_kbit():
    load = bus_load()
    assert load.bitrate == 500_000
    dbc = {m.name for m in cantools.database.load_file(str(DEFAULT_DBC)).messages}
    assert set(load.per_message) == dbc | set(j1939_intervals())
    assert load.total < 0.40
    # the valve command: one 160-bit frame every 5 ms
    assert abs(load.per_message["EPC_ValveCmd"] - 160 / 0.005 / 500_000) < 1e-12


def test_event_message_counts_at_its_least_interval():
    load = bus_load()
    assert load.intervals["EPC_Control"] == 0.1


def test_bus_load_scales_inversely_with_bitrate():
    assert abs(bus_load(bitrate=250_000).total - 2 * bus_load().total) < 1e-12


def test_j1939_traffic_at_its_worst_adds_dm1_frames_every_100_ms_and_bam_packets_every_50_ms():
    with_j1939, without = bus_load(), bus_load(j1939=False)
    assert set(with_j1939.per_message) - set(without.per_message) == set(j1939_intervals())
    # 160-bit frames: 10 a second of DM1 on change, 20 a second of BAM packets
    assert abs(with_j1939.total - without.total - 30 * 160 / 500_000) < 1e-12


def test_bam_sessions_back_to_back_on_the_node_never_come_closer_than_the_interval_counted():
    from epc_hil.j1939.dtc import Dtc, DtcTable, Rule
    from epc_hil.j1939.name import Name
    from epc_hil.j1939.node import J1939Node, NodeConfig

    rules = tuple(Rule("valve.coil_open", {"valve": v}, None, Dtc(520200 + k, 5), "amber", "")
                  for k, v in enumerate(("sl", "bl", "se", "be")))
    node = J1939Node(NodeConfig(Name(), 0x8C, dtc_table=DtcTable(rules), diagnoses=True))
    times = []
    for k in range(5000):  # faults changing every 30 ms: DM1 by BAM as often as it may go
        t = k * 1e-3
        faults = [("valve.coil_open", {"valve": v}) for v in ("sl", "bl", "se", "be")[:2 + (k // 30) % 3]]
        times += [t for f in node.frames_due(t, faults) if f.arbitration_id >> 8 & 0xFF00 in (0xEC00, 0xEB00)]
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert len(times) > 50 and min(gaps) >= j1939_intervals()["DM1 (TP.BAM, sessions back to back)"] - 1e-9