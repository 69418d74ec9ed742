"""A command signal that can decode outside what the plant accepts is refused at start-up, or
clamped and counted where the mapping asks for it: no frame on the bus can end a run."""

import can
import numpy as np
import pytest

from epc_hil import Emulator
from epc_hil.codec import PlantCodec
from epc_hil.codec.database import DEFAULT_DBC, DEFAULT_MAPPING, load
from epc_hil.errors import ConfigError

MD_SL = ' SG_ MD_SL : 16|12@1+ (0.025,0) [0|100] "%" EPC'
MD_SL_MAPPING = 'md_sl = { message = "EPC_ValveCmd", signal = "MD_SL", unit = "%", scale = 100.0 }'
# The frame of `cansend vcan0 0CFF1003#7D00FF0F00000000`: counter 0, a valid P01 CRC, MD_SL raw
# 4095 (102.375 % at 0.025 %/bit), the other duties 0.
FULL_SCALE = can.Message(arbitration_id=0x0CFF1003, is_extended_id=True,
                         data=bytes.fromhex("7D00FF0F00000000"))

# Matrices real DBCs have: a duty signal with no range, a range above 100 %, a signed signal,
# an offset signal, and a mapping with scale 1 on a % signal.
WIDE = {
    "no range [0|0]": (' SG_ MD_SL : 16|12@1+ (0.025,0) [0|0] "%" EPC', "0..102.375 %", "0..1.02375"),
    "range above 100 %": (' SG_ MD_SL : 16|12@1+ (0.025,0) [0|102.375] "%" EPC', "0..102.375 %", "0..1.02375"),
    "signed": (' SG_ MD_SL : 16|12@1- (0.025,0) [0|0] "%" EPC', "-51.2..51.175 %", "-0.512..0.51175"),
    "offset": (' SG_ MD_SL : 16|12@1+ (0.025,-2.5) [-2.5|100] "%" EPC', "-2.5..99.875 %", "-0.025..0.99875"),
}


def matrix(tmp_path, signal=MD_SL, entry=MD_SL_MAPPING):
    dbc, mapping = tmp_path / "m.dbc", tmp_path / "m.toml"
    text = DEFAULT_DBC.read_text()
    assert MD_SL in text
    dbc.write_text(text.replace(MD_SL, signal))
    text = DEFAULT_MAPPING.read_text()
    assert MD_SL_MAPPING in text
    mapping.write_text(text.replace(MD_SL_MAPPING, entry))
    return dbc, mapping


def clamped(entry=MD_SL_MAPPING):
    return entry.replace(" }", ", clamp = true }")


@pytest.mark.parametrize("case", WIDE)
def test_a_duty_signal_that_can_decode_outside_0_1_is_refused_naming_file_key_message_and_signal(tmp_path, case):
    signal, dbc_range, si_range = WIDE[case]
    dbc, mapping = matrix(tmp_path, signal)
    with pytest.raises(ConfigError) as refused:
        load(dbc, mapping)
    text = str(refused.value)
    assert text.startswith(f"{mapping}: [inputs] md_sl: EPC_ValveCmd.MD_SL decodes to {dbc_range} ({si_range} as md_sl)")
    assert "outside the plant's [0, 1]" in text and str(dbc) in text and "clamp = true" in text
    assert "\n" not in text


def test_scale_1_on_a_percent_signal_is_refused(tmp_path):
    dbc, mapping = matrix(tmp_path, entry=MD_SL_MAPPING.replace("100.0", "1"))
    with pytest.raises(ConfigError, match=r"\[inputs\] md_sl: EPC_ValveCmd.MD_SL decodes to 0..100 % "
                                          r"\(0..100 as md_sl\)"):
        load(dbc, mapping)


def test_the_project_matrix_and_a_range_inside_0_1_load():
    load()
    assert [(b.raw_lo, b.raw_hi) for b in load().inputs] == [(0, 4000)] * 4


def test_clamp_must_be_a_boolean_and_belongs_to_inputs_only(tmp_path):
    dbc, mapping = matrix(tmp_path, entry=MD_SL_MAPPING.replace(" }", ", clamp = 1 }"))
    with pytest.raises(ConfigError, match=r"\[inputs\] md_sl: clamp must be true or false, not 1"):
        load(dbc, mapping)
    text = DEFAULT_MAPPING.read_text().replace('signal = "P_CH", unit = "bar"', 'signal = "P_CH", clamp = true, unit = "bar"')
    mapping.write_text(text)
    with pytest.raises(ConfigError, match=r"\[signals\] p_ch: unknown key 'clamp'"):
        load(DEFAULT_DBC, mapping)


def test_a_clamp_that_leaves_nothing_inside_is_refused(tmp_path):
    dbc, mapping = matrix(tmp_path, ' SG_ MD_SL : 16|12@1+ (0.025,200) [200|300] "%" EPC', clamped())
    with pytest.raises(ConfigError, match="none of its values lies inside"):
        load(dbc, mapping)


@pytest.mark.parametrize("case", WIDE)
def test_with_clamp_every_raw_value_decodes_inside_0_1_and_those_outside_count_as_clamped(tmp_path, case):
    dbc, mapping = matrix(tmp_path, WIDE[case][0], clamped())
    plant = PlantCodec(load(dbc, mapping))
    e2e = plant.matrix.messages["EPC_ValveCmd"].e2e
    seen_clamped = 0
    for counter, raw in enumerate(range(0, 4096, 7)):
        data = bytearray(8)
        data[2], data[3] = raw & 0xFF, raw >> 8
        e2e.seal(data, counter % 15)
        plant.receive(can.Message(arbitration_id=0x0CFF1003, is_extended_id=True, data=data), 0.0)
        duty = plant.command(0.0)[0][0]
        assert 0.0 <= duty <= 1.0
        seen_clamped += plant.receiver.last_outcome == "clamped"
    assert plant.counts["clamped"] == seen_clamped > 0
    assert plant.counts["ok"] + seen_clamped == len(range(0, 4096, 7))


def test_the_full_scale_frame_keeps_a_run_going_on_a_clamping_matrix(tmp_path):
    dbc, mapping = matrix(tmp_path, WIDE["no range [0|0]"][0], clamped())
    with Emulator(dbc=dbc, mapping=mapping) as emulator:
        with can.Bus(interface="virtual", channel=emulator.channel) as ecu:
            ecu.send(FULL_SCALE)
            emulator.run_for(0.02)
        assert emulator.codec.counts["clamped"] == 1
        np.testing.assert_array_equal(emulator.duties, [1.0, 0.0, 0.0, 0.0])
