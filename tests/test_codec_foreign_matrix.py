"""Another ECU's matrix: 11-bit ids, Motorola and Intel signals, other units, no code changes."""

import can
import cantools
import numpy as np
import pytest

from epc_hil.codec.database import load
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.plant.state import N_SIGNALS, SIGNAL_NAMES
from j1850 import crc8_j1850

FOREIGN_DBC = """VERSION ""
NS_ :
BS_:
BU_: ECU ACT

BO_ 256 CLUTCH_CMD: 8 ECU
 SG_ Cmd_Chk : 7|8@0+ (1,0) [0|255] "" ACT
 SG_ Cmd_Alive : 11|4@0+ (1,0) [0|15] "" ACT
 SG_ Duty_LoadSmall : 23|16@0+ (0.01,0) [0|100] "%" ACT
 SG_ Duty_LoadBig : 39|16@0+ (0.01,0) [0|100] "%" ACT
 SG_ Duty_ExhSmall : 48|8@1+ (0.5,0) [0|100] "%" ACT
 SG_ Duty_ExhBig : 56|8@1+ (0.5,0) [0|100] "%" ACT

BO_ 512 ACT_FB: 8 ACT
 SG_ ChamberPressure : 7|16@0+ (0.1,0) [0|2000] "kPa" ECU
 SG_ StrokePos : 23|16@0- (0.01,0) [-100|100] "mm" ECU
 SG_ Temp : 39|8@0+ (1,-40) [-40|215] "degC" ECU
 SG_ Mode : 47|8@0+ (1,0) [0|255] "" ECU

BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;
BA_DEF_ SG_ "GenSigStartValue" INT 0 65535;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_DEF_DEF_ "GenSigStartValue" 0;
BA_ "GenMsgCycleTime" BO_ 256 10;
BA_ "GenMsgCycleTime" BO_ 512 20;
BA_ "GenSigStartValue" SG_ 512 Mode 5;
"""

FOREIGN_MAPPING = """
[codec]
command_timeout = 0.1

[e2e]  # CRC-8/SAE-J1850 over data ID low, high byte and the payload; counter 0..15
CLUTCH_CMD = { profile = "custom", counter = "Cmd_Alive", crc = "Cmd_Chk", data_id = 0x0100, data_id_mode = "both", polynomial = 0x1D, init = 0xFF, xorout = 0xFF, counter_max = 15, max_delta_counter = 1 }

[inputs]
md_sl = { message = "CLUTCH_CMD", signal = "Duty_LoadSmall", unit = "%", scale = 100.0 }
md_bl = { message = "CLUTCH_CMD", signal = "Duty_LoadBig", unit = "%", scale = 100.0 }
md_se = { message = "CLUTCH_CMD", signal = "Duty_ExhSmall", unit = "%", scale = 100.0 }
md_be = { message = "CLUTCH_CMD", signal = "Duty_ExhBig", unit = "%", scale = 100.0 }

[signals]
p_ch = { message = "ACT_FB", signal = "ChamberPressure", unit = "kPa", scale = 1e-3 }
x_pst = { message = "ACT_FB", signal = "StrokePos", unit = "mm", scale = 1e3, offset = -10.0 }
T_ch = { message = "ACT_FB", signal = "Temp", unit = "degC", offset = -273.15 }
"""


@pytest.fixture
def foreign(tmp_path):
    dbc, mapping = tmp_path / "foreign.dbc", tmp_path / "foreign.toml"
    dbc.write_text(FOREIGN_DBC)
    mapping.write_text(FOREIGN_MAPPING)
    return load(dbc, mapping), cantools.database.load_file(str(dbc))


def test_foreign_command_encoded_by_cantools_drives_the_plant(foreign):
    matrix, db = foreign
    plant = PlantCodec(matrix)
    message = db.get_message_by_name("CLUTCH_CMD")
    for counter in range(3):
        data = bytearray(message.encode({"Cmd_Chk": 0, "Cmd_Alive": counter, "Duty_LoadSmall": 37.25,
                                         "Duty_LoadBig": 0, "Duty_ExhSmall": 0, "Duty_ExhBig": 99.5}))
        data[0] = crc8_j1850(bytes([0x00, 0x01]) + data[1:])
        plant.receive(can.Message(arbitration_id=0x100, is_extended_id=False, data=data), counter * 0.01)
    assert plant.counts["ok"] == 3
    np.testing.assert_allclose(plant.command(0.02)[0], [0.3725, 0.0, 0.0, 0.995])
    assert not plant.command(0.12)[1] and plant.command(0.121)[1]  # its own 100 ms timeout


def test_foreign_feedback_decodes_with_cantools_in_the_foreign_units(foreign):
    matrix, db = foreign
    s = np.zeros(N_SIGNALS)
    s[SIGNAL_NAMES.index("p_ch")] = 6.5e5
    s[SIGNAL_NAMES.index("x_pst")] = 0.0042  # 4.2 mm from the stop, 10 mm below the foreign zero
    s[SIGNAL_NAMES.index("T_ch")] = 313.15
    (frame,) = PlantCodec(matrix).frames_due(0.0, s, {})
    assert frame.arbitration_id == 0x200 and not frame.is_extended_id
    decoded = db.decode_message(0x200, frame.data, decode_choices=False)
    assert decoded["ChamberPressure"] == pytest.approx(650.0)
    assert decoded["StrokePos"] == pytest.approx(-5.8)
    assert decoded["Temp"] == 40
    assert decoded["Mode"] == 5  # unmapped: its start value


def test_foreign_command_of_the_ecu_side_decodes_with_cantools(foreign):
    matrix, db = foreign
    (frame,) = EcuCodec(matrix).command_frames(np.array([0.5, 0.25, 0.0, 1.0]))
    decoded = db.decode_message(0x100, frame.data, decode_choices=False)
    assert [decoded[k] for k in ("Duty_LoadSmall", "Duty_LoadBig", "Duty_ExhSmall", "Duty_ExhBig")] == [50, 25, 0, 100]
    assert frame.data[0] == crc8_j1850(bytes([0x00, 0x01]) + frame.data[1:])
