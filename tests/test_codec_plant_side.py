import can
import numpy as np
import pytest

from epc_hil.codec.database import DEFAULT_DBC, DEFAULT_MAPPING, load
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.errors import EpcHilError
from epc_hil.plant.state import N_SIGNALS, SIGNAL_NAMES

PERIOD = 1e-3
DUTIES = np.array([0.4, 0.125, 0.0, 0.0])


@pytest.fixture
def pair():
    matrix = load()
    return PlantCodec(matrix), EcuCodec(matrix)


def command(ecu, duties=DUTIES, t=0.0) -> can.Message:
    (frame,) = ecu.command_frames(duties, t)
    return frame


def resealed(frame: can.Message, e2e, **changes) -> can.Message:
    """``frame`` with payload bytes changed and sealed again (a valid CRC for its counter)."""
    data = bytearray(frame.data)
    for index, value in changes.items():
        data[int(index[1:])] = value
    e2e.seal(data, e2e.counter(data))
    return can.Message(arbitration_id=frame.arbitration_id, is_extended_id=True, data=data)


def test_valid_command_gives_its_duties_and_arrival_time(pair):
    plant, ecu = pair
    plant.receive(command(ecu), 0.0123)
    duties, timed_out = plant.command(0.013)
    np.testing.assert_allclose(duties, DUTIES, atol=0.00025 / 2)
    assert not timed_out
    assert plant.t_command == 0.0123
    assert plant.counts["ok"] == 1


def test_no_command_yet_means_valves_off_without_a_timeout_event(pair):
    plant, _ = pair
    duties, timed_out = plant.command(1.0)
    assert timed_out and not duties.any()
    assert plant.timeouts == 0


@pytest.mark.parametrize("spoil, outcome", [
    (lambda f, e2e: can.Message(arbitration_id=f.arbitration_id, data=bytes([f.data[0] ^ 0x01]) + f.data[1:]), "crc_error"),
    (lambda f, e2e: can.Message(arbitration_id=f.arbitration_id, data=f.data[:7]), "wrong_length"),
    (lambda f, e2e: resealed(f, e2e, b1=f.data[1] - 1), "counter_repeated"),
    # 5 ms after the last frame: MaxDeltaCounterInit 1, one run of the check, a jump of 2 allowed
    (lambda f, e2e: resealed(f, e2e, b1=f.data[1] + 2), "counter_skipped"),
])
def test_each_protection_error_is_counted_by_kind_and_the_last_valid_command_holds(pair, spoil, outcome):
    plant, ecu = pair
    plant.receive(command(ecu, DUTIES, 0.0), 0.0)
    e2e = plant.matrix.messages["EPC_ValveCmd"].e2e
    bad = spoil(command(ecu, np.ones(4), 0.005), e2e)
    plant.receive(bad, 0.005)
    assert plant.counts[outcome] == 1
    assert plant.protection_errors == 1
    np.testing.assert_allclose(plant.command(0.006)[0], DUTIES, atol=1e-3)
    assert plant.t_command == 0.0


def test_a_frame_lost_on_the_way_costs_nothing_its_successor_is_applied_as_some_lost(pair):
    plant, ecu = pair
    plant.receive(command(ecu), 0.0)
    command(ecu)  # lost on the way
    plant.receive(command(ecu, np.ones(4)), 0.010)
    plant.receive(command(ecu, np.ones(4)), 0.015)
    assert plant.counts["counter_some_lost"] == 1 and plant.counts["ok"] == 2 and plant.protection_errors == 0
    np.testing.assert_allclose(plant.command(0.015)[0], np.ones(4))


def test_frames_lost_over_a_gap_are_explained_by_the_cycles_without_frames(pair):
    plant, ecu = pair
    plant.receive(command(ecu), 0.0)
    for _ in range(6):
        command(ecu)  # 30 ms of frames lost: six cycles without a frame widen the allowed jump
    plant.receive(command(ecu, np.ones(4)), 0.035)
    assert plant.counts["counter_some_lost"] == 1 and plant.protection_errors == 0


def test_a_counter_jump_the_time_does_not_explain_is_refused_until_the_sequence_comes_back(pair):
    plant, ecu = pair
    e2e = plant.matrix.messages["EPC_ValveCmd"].e2e
    plant.receive(command(ecu), 0.0)  # counter 0: the reference
    jumped = [resealed(command(ecu, np.ones(4)), e2e, b1=7 + k) for k in range(3)]  # 7, 8, 9 at 5 ms each
    for k, frame in enumerate(jumped):
        plant.receive(frame, 0.005 * (k + 1))
    # No sync counter (SyncCounterInit 0): the reference stays 0, the allowed jump widens by one per run.
    assert plant.counts["counter_skipped"] == 3 and plant.t_command == 0.0


def test_out_of_range_duty_is_clamped_counted_and_applied(pair):
    plant, ecu = pair
    frame = command(ecu)
    e2e = plant.matrix.messages["EPC_ValveCmd"].e2e
    # MD_SL (bits 16..27) = 4095 counts = 102.375 %
    plant.receive(resealed(frame, e2e, b2=0xFF, b3=frame.data[3] | 0x0F), 0.0)
    assert plant.counts["clamped"] == 1
    assert plant.command(0.0)[0][0] == 1.0


def test_command_timeout_zeroes_duties_counts_once_and_valid_commands_resume(pair):
    plant, ecu = pair
    t = 0.0
    for _ in range(3):
        plant.receive(command(ecu, DUTIES, t), t)
        t += 0.005
    last = t - 0.005
    assert not plant.command(last + 0.050)[1]  # exactly the timeout: still valid
    for k in range(1, 20):
        duties, timed_out = plant.command(last + 0.050 + k * PERIOD)
        assert timed_out and not duties.any()
    assert plant.timeouts == 1
    resume = last + 0.2
    plant.receive(command(ecu, DUTIES, resume), resume)
    duties, timed_out = plant.command(resume)
    assert not timed_out and duties[0] == pytest.approx(0.4)
    plant.command(resume + 0.051)
    assert plant.timeouts == 2


def test_configured_command_timeout_is_used(pair):
    plant = PlantCodec(command_timeout=0.2)
    ecu = EcuCodec()
    plant.receive(command(ecu), 0.0)
    assert not plant.command(0.15)[1]
    assert plant.command(0.21)[1]


def test_j1939_command_from_another_source_address_is_matched_by_pgn(pair):
    plant, ecu = pair
    frame = command(ecu)
    assert frame.arbitration_id == 0x0CFF1003
    plant.receive(can.Message(arbitration_id=0x0CFF1027, is_extended_id=True, data=frame.data), 0.0)
    assert plant.counts["ok"] == 1
    assert plant.command(0.0)[0][0] == pytest.approx(0.4)


def test_without_pgn_matching_another_source_address_is_an_unknown_id(tmp_path):
    path = tmp_path / "mapping.toml"
    path.write_text(DEFAULT_MAPPING.read_text().replace("match_pgn = true", "match_pgn = false"))
    matrix = load(DEFAULT_DBC, path)
    plant, ecu = PlantCodec(matrix), EcuCodec(matrix)
    plant.receive(can.Message(arbitration_id=0x0CFF1027, is_extended_id=True, data=command(ecu).data), 0.0)
    assert plant.counts["unknown_id"] == 1 and plant.command(0.0)[1]


def test_strangers_own_frames_and_non_data_frames_are_counted_apart(pair):
    plant, _ = pair
    plant.receive(can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8)), 0.0)
    plant.receive(can.Message(arbitration_id=0x18FEF100, is_extended_id=True, data=bytes(8)), 0.0)
    plant.receive(can.Message(arbitration_id=0x0CFF208C, is_extended_id=True, data=bytes(8)), 0.0)  # own sensor frame
    plant.receive(can.Message(arbitration_id=0x0CFF1003, is_extended_id=True, is_remote_frame=True, dlc=8), 0.0)
    plant.receive(can.Message(is_error_frame=True), 0.0)
    assert plant.counts["unknown_id"] == 2
    assert plant.counts["not_for_us"] == 1
    assert plant.counts["not_data"] == 2
    assert plant.protection_errors == 0


def signals() -> np.ndarray:
    s = np.zeros(N_SIGNALS)
    s[SIGNAL_NAMES.index("p_ch")] = 3.5e5
    s[SIGNAL_NAMES.index("x_pst")] = 0.0105
    s[SIGNAL_NAMES.index("T_ch")] = 293.15
    return s


def test_sensor_frames_go_out_at_their_cycle_times_with_advancing_counters(pair):
    plant, _ = pair
    sent = []
    for k in range(100):
        sent += plant.frames_due(k * PERIOD, signals(), {})
    by_id = {}
    for f in sent:
        by_id.setdefault(f.arbitration_id, []).append(f)
    assert {hex(i): len(v) for i, v in by_id.items()} == {
        "0xcff208c": 20, "0x10ff218c": 10, "0x10ff228c": 10, "0x18ff238c": 1, "0x18ff2e8c": 1, "0x18ff2f8c": 1}
    e2e = plant.matrix.messages["EPC_Chamber"].e2e
    chamber = by_id[0x0CFF208C]
    assert [e2e.counter(f.data) for f in chamber] == [k % 15 for k in range(20)]  # profile 1: 14 wraps to 0
    assert all(e2e.valid(f.data) for f in chamber)


def test_late_calls_send_each_frame_once_instead_of_bursting(pair):
    plant, _ = pair
    assert [plant.message_of(f) for f in plant.frames_due(0.0, signals(), {})] == ["EPC_Chamber"]
    assert plant.frames_due(0.0004, signals(), {}) == []
    late = plant.frames_due(0.0473, signals(), {})  # 47 ms late: one frame of each message
    assert sorted(plant.message_of(f) for f in late) == sorted(plant.sent_messages)
    assert plant.frames_due(0.0474, signals(), {}) == []
    assert [plant.message_of(f) for f in plant.frames_due(0.050, signals(), {})] == ["EPC_Chamber"]


def test_start_delays_stagger_the_frames_so_no_millisecond_carries_two(pair):
    plant, _ = pair
    per_period = [len(plant.frames_due(k * PERIOD, signals(), {})) for k in range(1000)]
    assert max(per_period) == 1
    assert sum(per_period) == 200 + 100 + 100 + 10 + 10 + 10


def test_status_frame_carries_runtime_figures_and_codec_figures(pair):
    plant, ecu = pair
    plant.receive(can.Message(arbitration_id=0x0CFF1003, is_extended_id=True, data=bytes(7)), 0.0)
    for f in plant.frames_due(2.5, signals(), {"run_state": "Paused", "rt_factor": 1.02, "overruns": 3,
                                                "rx_lost": 300, "active_faults": 0b100001}):
        ecu.receive(f, 2.5)
    assert ecu.status == {"sim_time": 2.5, "run_state": "Paused", "cmd_timed_out": 1.0, "rt_factor": pytest.approx(1.02),
                          "overruns": 3.0, "protection_errors": 1.0, "cmd_timeouts": 0.0, "active_faults": 33.0,
                          "rx_lost": 255.0}  # saturated at the signal's maximum


def test_bus_fault_hooks_freeze_skip_corrupt_and_silence_a_message(pair):
    plant, ecu = pair

    def run_with(settings, periods=30):
        plant.apply_tx(settings)
        before = dict(ecu.counts)
        names = []
        for k in range(periods):
            t = run_with.t = run_with.t + PERIOD
            for f in plant.frames_due(t, signals(), {}):
                names.append(plant.message_of(f))
                ecu.receive(f, t)
        return {k: ecu.counts[k] - before[k] for k in ecu.counts}, names
    run_with.t = 0.0

    counts, _ = run_with({})
    assert counts["counter_repeated"] == counts["counter_skipped"] == counts["crc_error"] == 0
    counts, _ = run_with({"EPC_Chamber": {"counter": "freeze"}})
    assert counts["counter_repeated"] == 6
    counts, _ = run_with({"EPC_Chamber": {"counter": "skip"}})
    assert counts["counter_some_lost"] == 6  # every other value: a lost frame each, within MaxDeltaCounterInit
    counts, _ = run_with({"EPC_Currents": {"corrupt_crc": True}})
    assert counts["crc_error"] == 3
    _, names = run_with({"EPC_Chamber": {"enabled": False}})
    assert "EPC_Chamber" not in names and "EPC_Currents" in names
    assert plant.tx_settings["EPC_Chamber"].enabled is False
    with pytest.raises(EpcHilError, match="EPC_Nothing"):
        plant.apply_tx({"EPC_Nothing": {"enabled": False}})
    with pytest.raises(EpcHilError, match="sometimes"):
        plant.apply_tx({"EPC_Chamber": {"counter": "sometimes"}})


def test_control_frames_become_requests_popped_oldest_first(pair):
    plant, ecu = pair
    plant.receive(ecu.control_frame("Pause"), 0.1)
    plant.receive(ecu.control_frame("TriggerEvent", 7), 0.2)
    plant.receive(ecu.control_frame("None"), 0.3)
    requests = plant.pop_requests()
    assert [(r.request, r.event_id, r.t) for r in requests] == [("Pause", 0, 0.1), ("TriggerEvent", 7, 0.2)]
    assert plant.pop_requests() == []


def test_sensor_quantum_and_noise_of_the_mapping_act_before_encoding(tmp_path):
    path = tmp_path / "mapping.toml"
    path.write_text(DEFAULT_MAPPING.read_text().replace(
        'signal = "P_CH", unit = "bar", scale = 1e-5 }', 'signal = "P_CH", unit = "bar", scale = 1e-5, noise = 2000.0 }').replace(
        'signal = "X_PST", unit = "mm", scale = 1e3 }', 'signal = "X_PST", unit = "mm", scale = 1e3, quantum = 0.0005 }'))
    matrix = load(DEFAULT_DBC, path)
    plant, ecu = PlantCodec(matrix, seed=3), EcuCodec(matrix)
    pressures, positions = [], []
    for k in range(400):
        for f in plant.frames_due(k * 0.005, signals(), {}):
            ecu.receive(f, k * 0.005)
        pressures.append(ecu.value("p_ch"))
        positions.append(ecu.value("x_pst"))
    assert np.mean(pressures) == pytest.approx(3.5e5, abs=300)
    assert np.std(pressures) == pytest.approx(2000.0, rel=0.15)
    assert set(np.round(positions, 6)) == {0.0105}  # 10.5 mm is a multiple of 0.5 mm
    s = signals()
    s[SIGNAL_NAMES.index("x_pst")] = 0.0107
    plant.transmitter.reset()
    for f in plant.frames_due(0.0, s, {}):
        ecu.receive(f, 0.0)
    assert ecu.value("x_pst") == pytest.approx(0.0105)


def test_out_of_range_sensor_value_is_clamped_into_the_dbc_range_and_nan_is_refused(pair):
    plant, ecu = pair
    s = signals()
    s[SIGNAL_NAMES.index("p_ch")] = 20e5  # above the 16 bar of Table 8
    for f in plant.frames_due(0.0, s, {}):
        ecu.receive(f, 0.0)
    assert ecu.value("p_ch") == pytest.approx(16e5)
    assert plant.transmitter.clamped == 1 and plant.transmitter.clamped_by == {"p_ch": 1}
    s[SIGNAL_NAMES.index("p_ch")] = np.nan
    with pytest.raises(EpcHilError, match="p_ch = nan in EPC_Chamber.P_CH"):
        plant.frames_due(1.0, s, {})


def test_reset_forgets_command_and_counters_but_keeps_fault_settings(pair):
    plant, ecu = pair
    plant.receive(command(ecu), 0.0)
    plant.apply_tx({"EPC_Chamber": {"enabled": False}})
    plant.reset()
    assert plant.command(0.0)[1]
    fresh = EcuCodec()
    plant.receive(command(fresh), 0.01)  # counter 0 again: accepted after the reset
    assert plant.counts["ok"] == 2
    assert plant.tx_settings["EPC_Chamber"].enabled is False


def test_receiver_tells_the_verdict_and_message_of_the_latest_frame(pair):
    plant, ecu = pair
    plant.receive(command(ecu), 0.0)
    assert (plant.receiver.last_outcome, plant.receiver.last_message) == ("ok", "EPC_ValveCmd")
    plant.receive(command(ecu), 0.005)
    plant.receive(can.Message(arbitration_id=0x0CFF1003, is_extended_id=True, data=bytes(8)), 0.01)
    assert (plant.receiver.last_outcome, plant.receiver.last_message) == ("crc_error", "EPC_ValveCmd")
    plant.receive(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8)), 0.02)
    assert (plant.receiver.last_outcome, plant.receiver.last_message) == ("unknown_id", None)
