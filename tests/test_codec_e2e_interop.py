"""A TCU with a stock AUTOSAR E2E library against the emulator: autosar-e2e's E2E_P01Protect
protects the commands (the library keeps its own counter in the frame, 0..14 and round), and
its E2E_P01Check checks every frame the emulator sends. The payload is cantools' encoding."""

import can
import cantools
import e2e
import numpy as np

from epc_hil.codec.database import DEFAULT_DBC
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.plant.state import D_NOMINAL, SIGNAL_NAMES

VALVE_CMD_ID, VALVE_CMD_DATA_ID = 0x0CFF1003, 0xFF10  # the data ID is the PGN


def tcu_frames(n: int, period: float = 0.005):
    """``n`` commands as a TCU would send them: cantools encodes, E2E_P01Protect counts and seals."""
    valve = cantools.database.load_file(str(DEFAULT_DBC)).get_message_by_name("EPC_ValveCmd")
    frames, counter = [], None
    for k in range(n):
        data = bytearray(valve.encode({"ValveCmd_CRC": 0, "ValveCmd_Counter": 0 if counter is None else counter,
                                       "MD_SL": 40.0, "MD_BL": 0, "MD_SE": 0, "MD_BE": 12.5}))
        # The first frame carries counter 0; after that the library increments modulo 15 itself.
        e2e.p01.e2e_p01_protect(data, VALVE_CMD_DATA_ID, data_id_mode=e2e.p01.E2E_P01_DATAID_BOTH,
                                increment_counter=counter is not None)
        counter = data[1] & 0x0F
        frames.append((k * period, can.Message(arbitration_id=VALVE_CMD_ID, is_extended_id=True, data=data)))
    return frames


def test_a_tcu_protecting_with_autosar_e2e_drives_the_emulator_with_no_protection_error():
    plant = PlantCodec()
    frames = tcu_frames(40)
    counters = [msg.data[1] & 0x0F for _, msg in frames]
    assert counters[:16] == list(range(15)) + [0] and max(counters) == 14  # 14 wraps to 0, twice in 40
    for t, msg in frames:
        plant.receive(msg, t)
    assert plant.counts["ok"] == 40 and plant.protection_errors == 0
    np.testing.assert_allclose(plant.command(frames[-1][0])[0], [0.4, 0.0, 0.0, 0.125])


def test_every_frame_the_emulator_sends_passes_autosar_e2e_check_with_the_pgn_as_data_id():
    plant = PlantCodec()
    signals = np.array([dict(p_ch=4.2e5, x_pst=0.0125, T_ch=301.0, U_sup=D_NOMINAL[0],
                             p_sup=D_NOMINAL[1]).get(name, 0.0) for name in SIGNAL_NAMES])
    sent = [f for k in range(400) for f in plant.frames_due(k * 1e-3, signals, {"run_state": "Running"})]
    by_id = {}
    for frame in sent:
        pgn = (frame.arbitration_id >> 8) & 0x3FFFF
        assert e2e.p01.e2e_p01_check(bytearray(frame.data), pgn, data_id_mode=e2e.p01.E2E_P01_DATAID_BOTH), frame
        by_id.setdefault(frame.arbitration_id, []).append(frame.data[1] & 0x0F)
    assert len(by_id) == 6 and len(by_id[0x0CFF208C]) == 80
    for counters in by_id.values():
        assert counters == [k % 15 for k in range(len(counters))]
