"""The codec against cantools, the reference reader of DBC files: same bits, same values."""

import random
import re
import shutil
import subprocess
import sys
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from epc_hil.codec.database import DEFAULT_DBC
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.layout import Field, join
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.plant.state import N_SIGNALS, SIGNAL_NAMES

CANTOOLS = shutil.which("cantools", path=str(Path(sys.executable).parent)) or "cantools"


def cantools_decode(frames) -> dict[str, dict[str, str]]:
    """Run ``cantools decode`` on candump -L lines; physical values by message and signal."""
    lines = "".join(f"(0.000000) vcan0 {f.arbitration_id:08X}#{f.data.hex().upper()}\n" for f in frames)
    out = subprocess.run([CANTOOLS, "decode", "--single-line", str(DEFAULT_DBC)], input=lines,
                         capture_output=True, text=True, check=True, timeout=60).stdout
    decoded = {}
    for match in re.finditer(r":: (\w+)\((.*)\)", out):
        decoded[match[1]] = dict(pair.split(": ", 1) for pair in match[2].split(", "))
    return decoded


def number(text: str) -> float:
    return float(text.split()[0])


def test_cantools_dump_prints_the_matrix_with_j1939_fields():
    out = subprocess.run([CANTOOLS, "dump", str(DEFAULT_DBC)], capture_output=True, text=True,
                         check=True, timeout=60).stdout
    for name in ("EPC_ValveCmd", "EPC_Chamber", "EPC_Currents", "EPC_Voltages", "EPC_Supply", "EPC_Status",
                 "EPC_Diag", "EPC_Control"):
        assert f"Name:           {name}" in out
    assert "PGN:            0x0ff10" in out and "Source:         0x03" in out and "Source:         0x8c" in out


def test_every_signal_has_unit_or_is_a_count_range_and_comment():
    db = cantools.database.load_file(str(DEFAULT_DBC))
    for m in db.messages:
        assert m.comment, m.name
        for s in m.signals:
            assert s.comment, f"{m.name}.{s.name}"
            assert s.minimum is not None and s.maximum is not None and s.minimum < s.maximum, s.name
    status = db.get_message_by_name("EPC_Status").get_signal_by_name("RunState")
    assert status.choices and db.get_message_by_name("EPC_Control").get_signal_by_name("Request").choices


SENSED = {"p_ch": 4.321e5, "x_pst": 0.01234, "T_ch": 310.0, "i_sl": 1.234, "i_be": 3.999,
          "u_term_sl": 23.5, "u_term_be": -52.0, "U_sup": 24.2, "p_sup": 9.5e5}


@pytest.fixture(scope="module")
def decoded_by_cantools_cli():
    """One ``cantools decode`` run over a cycle of sensor frames and a valve command."""
    s = np.zeros(N_SIGNALS)
    for name, v in SENSED.items():
        s[SIGNAL_NAMES.index(name)] = v
    frames = PlantCodec().frames_due(12.345, s, {"run_state": "Running", "rt_factor": 1.5})
    frames += EcuCodec().command_frames(np.array([0.5, 0.0125, 0.0, 1.0]))
    return cantools_decode(frames)


def test_sensor_frames_of_the_codec_decode_with_cantools_cli_to_the_physical_values(decoded_by_cantools_cli):
    decoded = decoded_by_cantools_cli
    assert number(decoded["EPC_Chamber"]["P_CH"]) == pytest.approx(4.321, abs=0.0005)
    assert number(decoded["EPC_Chamber"]["X_PST"]) == pytest.approx(12.34, abs=0.0005)
    assert number(decoded["EPC_Chamber"]["T_CH"]) == pytest.approx(36.85, abs=0.005)
    assert number(decoded["EPC_Currents"]["I_SL"]) == pytest.approx(1.234, abs=0.0005)
    assert number(decoded["EPC_Currents"]["I_BE"]) == pytest.approx(3.999, abs=0.0005)
    assert number(decoded["EPC_Voltages"]["U_TERM_SL"]) == pytest.approx(23.5, abs=0.0125)
    assert number(decoded["EPC_Voltages"]["U_TERM_BE"]) == pytest.approx(-52.0, abs=0.0125)
    assert number(decoded["EPC_Supply"]["U_SUP"]) == pytest.approx(24.2, abs=0.0005)
    assert number(decoded["EPC_Supply"]["P_SUP"]) == pytest.approx(9.5, abs=0.0005)
    assert decoded["EPC_Status"]["RunState"] == "Running"
    assert number(decoded["EPC_Status"]["SimTime"]) == pytest.approx(12.345, abs=0.0005)
    assert number(decoded["EPC_Status"]["RealTimeFactor"]) == pytest.approx(1.5)


def test_command_frame_of_the_ecu_side_decodes_with_cantools_cli_to_percent(decoded_by_cantools_cli):
    decoded = decoded_by_cantools_cli["EPC_ValveCmd"]
    assert [number(decoded[k]) for k in ("MD_SL", "MD_BL", "MD_SE", "MD_BE")] == [50.0, 1.25, 0.0, 100.0]


def test_frames_encoded_by_cantools_are_accepted_by_the_codec():
    db = cantools.database.load_file(str(DEFAULT_DBC))
    valve = db.get_message_by_name("EPC_ValveCmd")
    plant = PlantCodec()
    e2e = plant.matrix.messages["EPC_ValveCmd"].e2e
    for counter in range(20):
        data = bytearray(valve.encode({"ValveCmd_CRC": 0, "ValveCmd_Counter": counter % 15, "MD_SL": 12.5,
                                       "MD_BL": 0, "MD_SE": 0, "MD_BE": 87.5}))
        e2e.seal(data, counter % 15)
        plant.receive(can.Message(arbitration_id=valve.frame_id, is_extended_id=True, data=data), counter * 0.005)
    assert plant.counts["ok"] == 20
    np.testing.assert_allclose(plant.command(0.1)[0], [0.125, 0, 0, 0.875])


MIXED_DBC = """VERSION ""
NS_ :
BS_:
BU_: A
BO_ 291 Mixed: 8 A
 SG_ Intel_s : 3|11@1- (0.5,-3) [-500|500] "V" A
 SG_ Moto_u : 23|12@0+ (0.01,0) [0|40] "A" A
 SG_ Moto_s : 33|9@0- (1,0) [-256|255] "" A
 SG_ Intel_u : 50|14@1+ (0.25,10) [10|4000] "" A
"""


def test_bit_placement_agrees_with_cantools_for_intel_motorola_signed_and_unsigned(tmp_path):
    path = tmp_path / "mixed.dbc"
    path.write_text(MIXED_DBC)
    message = cantools.database.load_file(str(path)).get_message_by_name("Mixed")
    fields = [Field.from_signal(s, message.length) for s in message.signals]
    rng = random.Random(5)
    for _ in range(300):
        raws = {f.name: rng.randint(f.raw_lo, f.raw_hi) for f in fields}
        le = sum(f.place(raws[f.name]) for f in fields if not f.big_endian)
        be = sum(f.place(raws[f.name]) for f in fields if f.big_endian)
        ours = bytes(join(le, be, message.length))
        assert ours == message.encode(raws, scaling=False)
        decoded = message.decode(ours, decode_choices=False, scaling=False)
        assert decoded == raws
