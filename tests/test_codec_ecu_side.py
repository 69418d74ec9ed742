import can
import numpy as np
import pytest

from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.errors import EpcHilError
from epc_hil.plant.state import N_SIGNALS, SIGNAL_NAMES


def test_sensor_values_travel_plant_to_ecu_in_si_within_the_signal_resolution():
    rng = np.random.default_rng(2)
    plant, ecu = PlantCodec(), EcuCodec()
    resolution = {"p_ch": 100.0, "p_sup": 100.0, "x_pst": 1e-6, "T_ch": 0.01, "U_sup": 0.001,
                  **{f"i_{v}": 0.001 for v in ("sl", "bl", "se", "be")},
                  **{f"u_term_{v}": 0.025 for v in ("sl", "bl", "se", "be")}}
    sent = 0
    for k in range(50):
        s = np.zeros(N_SIGNALS)
        s[SIGNAL_NAMES.index("p_ch")] = rng.uniform(1e5, 12e5)
        s[SIGNAL_NAMES.index("p_sup")] = rng.uniform(7e5, 12e5)
        s[SIGNAL_NAMES.index("x_pst")] = rng.uniform(0, 0.03)
        s[SIGNAL_NAMES.index("T_ch")] = rng.uniform(240, 380)
        s[SIGNAL_NAMES.index("U_sup")] = rng.uniform(16, 32)
        for v in ("sl", "bl", "se", "be"):
            s[SIGNAL_NAMES.index(f"i_{v}")] = rng.uniform(0, 4)
            s[SIGNAL_NAMES.index(f"u_term_{v}")] = rng.uniform(-60, 40)
        t = k * 0.1
        for period in range(10):  # every message falls due once in these 10 ms
            for f in plant.frames_due(t + period * 1e-3, s, {}):
                assert ecu.receive(f, t)
                sent += 1
        for name, step in resolution.items():
            assert abs(ecu.value(name) - s[SIGNAL_NAMES.index(name)]) <= step / 2 + 1e-9 * abs(s[SIGNAL_NAMES.index(name)]), name
        assert ecu.signal_time[SIGNAL_NAMES.index("p_ch")] == t
    assert ecu.counts["ok"] == sent and ecu.protection_errors == 0


def test_take_hands_out_the_inbox_and_values_it_routed_and_nothing_for_a_rejected_frame():
    plant, ecu = PlantCodec(), EcuCodec()
    s = np.linspace(1.0, 2.0, N_SIGNALS)
    s[SIGNAL_NAMES.index("p_ch")] = 3e5
    frames = [f for period in range(10) for f in plant.frames_due(period * 1e-3, s, {"run_state": 1})]
    for f in frames:
        box, values = ecu.take(f, 0.5)
        assert box is ecu.receiver.inboxes[ecu.receiver.last_message]
        assert len(values) == len(box.bindings)
        for value, slot in zip(values, ecu.slots[box.message.name]):
            if isinstance(slot, int):
                assert value == ecu.signals[slot] and ecu.signal_time[slot] == 0.5
            elif slot != "run_state":  # kept by its value-table name
                assert value == ecu.status[slot]
    assert ecu.status["run_state"] == "Running"
    assert ecu.take(frames[-1], 0.5) is None and ecu.receiver.last_outcome == "counter_repeated"


def test_unmapped_signals_stay_unknown():
    ecu = EcuCodec()
    assert np.isnan(ecu.value("r_sl")) and np.isnan(ecu.value("p_amb"))


def test_ecu_sends_commands_at_their_cycle_time_with_advancing_counter():
    ecu, plant = EcuCodec(), PlantCodec()
    frames = []
    for k in range(50):
        frames += ecu.frames_due(k * 1e-3, np.array([0.1, 0.0, 0.0, 0.0]))
    assert len(frames) == 10
    e2e = plant.matrix.messages["EPC_ValveCmd"].e2e
    assert [e2e.counter(f.data) for f in frames] == list(range(10))
    for f in frames:
        plant.receive(f, 0.0)
    assert plant.counts["ok"] == 10


def test_ecu_counts_protection_errors_on_sensor_frames_and_keeps_the_last_value():
    plant, ecu = PlantCodec(), EcuCodec()
    s = np.zeros(N_SIGNALS)
    s[SIGNAL_NAMES.index("p_ch")] = 2e5
    for f in plant.frames_due(0.0, s, {}):
        ecu.receive(f, 0.0)
    s[SIGNAL_NAMES.index("p_ch")] = 5e5
    plant.apply_tx({"EPC_Chamber": {"corrupt_crc": True}})
    chamber = [f for f in plant.frames_due(0.005, s, {}) if plant.message_of(f) == "EPC_Chamber"]
    assert not ecu.receive(chamber[0], 0.005)
    assert ecu.counts["crc_error"] == 1
    assert ecu.value("p_ch") == pytest.approx(2e5)


def test_command_frames_are_not_for_the_ecu():
    ecu = EcuCodec()
    for f in ecu.command_frames(np.zeros(4)):
        ecu.receive(f, 0.0)
    ecu.receive(ecu.control_frame("Run"), 0.0)
    assert ecu.counts["not_for_us"] == 2


def test_unknown_control_request_is_refused():
    with pytest.raises(EpcHilError, match="Fly"):
        EcuCodec().control_frame("Fly")


def test_control_frame_goes_out_from_the_test_host_address():
    frame = EcuCodec().control_frame("Reset")
    assert isinstance(frame, can.Message) and frame.arbitration_id == 0x18FF30F9
