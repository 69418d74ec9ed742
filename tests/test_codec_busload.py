import cantools

from epc_hil.codec.busload import bus_load, frame_bits
from epc_hil.codec.database import DEFAULT_DBC


def test_worst_case_frame_is_160_bits_extended_and_135_standard_with_8_bytes():
    assert frame_bits(8, extended=True) == 160
    assert frame_bits(8, extended=False) == 135
    assert frame_bits(0, extended=True) == 80


def test_default_matrix_worst_case_bus_load_is_under_40_percent_at_500_kbit():
    load = bus_load()
    assert load.bitrate == 500_000
    assert set(load.per_message) == {m.name for m in cantools.database.load_file(str(DEFAULT_DBC)).messages}
    assert load.total < 0.40
    # the valve command: one 160-bit frame every 5 ms
    assert abs(load.per_message["EPC_ValveCmd"] - 160 / 0.005 / 500_000) < 1e-12


def test_event_message_counts_at_its_least_interval():
    load = bus_load()
    assert load.intervals["EPC_Control"] == 0.1


def test_bus_load_scales_inversely_with_bitrate():
    assert abs(bus_load(bitrate=250_000).total - 2 * bus_load().total) < 1e-12
