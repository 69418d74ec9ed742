"""The mapping's [j1939] network management and the DTC table: defaults, and every mistake
refused before a bus opens, in one line naming the file, the key and what is allowed."""

import re

import pytest

from epc_hil.codec.database import DEFAULT_DBC, DEFAULT_MAPPING, load
from epc_hil.errors import ConfigError
from epc_hil.j1939.config import DEFAULT_DTC_TABLE
from epc_hil.j1939.dtc import Dtc, fault_parameters, load_dtc_table
from epc_hil.j1939.name import Name

MAPPING = DEFAULT_MAPPING.read_text()
TABLE = DEFAULT_DTC_TABLE.read_text()


def error(tmp_path, text: str, table: str | None = None) -> str:
    path = tmp_path / "mapping.toml"
    path.write_text(text)
    if table is not None:
        (tmp_path / "dtc.toml").write_text(table)
    with pytest.raises(ConfigError) as info:
        load(DEFAULT_DBC, path)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_default_nodes_and_their_names():
    m = load()
    epc, tcu = m.j1939["EPC"], m.j1939["TCU"]
    assert (epc.address, tcu.address) == (0x8C, 0x03) and set(m.j1939) == {"EPC", "TCU"}
    assert epc.name == Name(identity_number=0x0EC1, function=49) and not epc.name.arbitrary_address_capable
    assert epc.diagnoses and not tcu.diagnoses and epc.address_range == (128, 247)
    assert len(epc.dtc_table.rules) == len(load_dtc_table(DEFAULT_DTC_TABLE).rules) > 20


@pytest.mark.parametrize("field, value, allowed", [
    ("identity_number", "0x200000", "0..2097151 (21 bits)"),
    ("manufacturer_code", "2048", "0..2047 (11 bits)"),
    ("ecu_instance", "8", "0..7 (3 bits)"),
    ("function_instance", "32", "0..31 (5 bits)"),
    ("function", "256", "0..255 (8 bits)"),
    ("vehicle_system", "128", "0..127 (7 bits)"),
    ("vehicle_system_instance", "16", "0..15 (4 bits)"),
    ("industry_group", "8", "0..7 (3 bits)"),
    ("arbitrary_address_capable", "1", "true or false"),
])
def test_name_field_out_of_range_names_file_key_and_range(tmp_path, field, value, allowed):
    text = re.sub(r"(?m)^\[j1939\.name\.EPC\].*\n(\w+ = .*\n)*", f"[j1939.name.EPC]\n{field} = {value}\n", MAPPING)
    message = error(tmp_path, text)
    assert str(tmp_path / "mapping.toml") in message and f"[j1939.name.EPC] {field}" in message and allowed in message


@pytest.mark.parametrize("old, new, words", [
    ("[j1939.name.EPC]", "[j1939.name.EPC]\nserial = 3", ["[j1939.name.EPC] serial", "not a NAME field"]),
    ("[j1939.name.TCU]", "[j1939.name.GEARBOX]", ["[j1939.name.GEARBOX]", "no address"]),
    ("# [j1939.address_range]", "[j1939.address_range]\nEPC = [247, 128]", ["[j1939.address_range] EPC", "first <= last"]),
    ("# [j1939.address_range]", "[j1939.address_range]\nEPC = [128, 255]", ["[j1939.address_range] EPC", "0..253"]),
    ("# [j1939.address_range]", "[j1939.address_range]\nHOST = [128, 130]", ["[j1939.address_range] HOST", "[j1939.name]"]),
    ("# dtc_table = ", "dtc_table = 7 #", ["[j1939] dtc_table", "path"]),
    ("# dtc_table = ", "dtc_table = \"nowhere.toml\" #", ["nowhere.toml", "cannot read"]),
])
def test_other_mapping_mistakes_are_refused(tmp_path, old, new, words):
    assert old in MAPPING
    message = error(tmp_path, MAPPING.replace(old, new, 1))
    assert all(w in message for w in words), message


@pytest.mark.parametrize("old, new, words", [
    ('fault = "valve.coil_open"', 'fault = "valve.coil_broken"', ["dtc[0].fault", "valve.coil_broken"]),
    ('valve = "sl"\nspn = 520200\nfmi = 5', 'valve = "xl"\nspn = 520200\nfmi = 5', ["dtc[0].valve", "'xl'", "sl, bl, se, be"]),
    ("spn = 520200\nfmi = 5\ntext", "spn = 600000\nfmi = 5\ntext", ["dtc[0].spn", "1..524287"]),
    ("spn = 520200\nfmi = 5\ntext", "spn = 520200\nfmi = 32\ntext", ["dtc[0].fmi", "0..31"]),
    ('valve = "sl"\nspn = 520200', 'valve = "sl"\nlamp = "blue"\nspn = 520200', ["dtc[0].lamp", "amber"]),
    ('valve = "sl"\nspn = 520200', 'valve = "sl"\nsignal = "p_ch"\nspn = 520200', ["dtc[0].signal", "not a text parameter"]),
    ('when = "to < 16"', 'when = "voltage < 16"', ["when", "'voltage'", "numeric parameters of electric.supply_voltage: ramp, to"]),
])
def test_dtc_table_mistakes_are_refused(tmp_path, old, new, words):
    assert old in TABLE
    text = MAPPING.replace("# dtc_table = ", 'dtc_table = "dtc.toml" #', 1)
    message = error(tmp_path, text, TABLE.replace(old, new, 1))
    assert str(tmp_path / "dtc.toml") in message and all(w in message for w in words), message


def test_the_default_table_raises_what_the_electronics_see_and_nothing_else():
    table = load_dtc_table(DEFAULT_DTC_TABLE)
    raised = lambda kind, **params: set(table.raised([(kind, fault_parameters(kind, params))]))
    assert raised("valve.coil_open", valve="be") == {Dtc(520203, 5)}
    assert raised("valve.power_stage", valve="bl", mode="shorted") == {Dtc(520201, 3)}
    assert raised("sensor.short_to_ground", signal="p_ch") == {Dtc(520192, 4)}
    assert raised("sensor.out_of_range", signal="x_pst", value=0.05) == {Dtc(520193, 3)}
    assert raised("sensor.out_of_range", signal="x_pst", value=0.02) == set()  # inside the range: unseen
    assert raised("electric.supply_voltage", to=12.0) == {Dtc(168, 1)}
    assert raised("electric.supply_voltage", to=17.0) == {Dtc(168, 18)}
    assert raised("electric.supply_voltage", to=24.0) == set()
    assert raised("pneumatic.supply_pressure", to=5e5) == {Dtc(46, 18)}
    assert raised("sensor.drift", signal="x_pst", rate=0.01) == set()
    assert raised("mechanic.load_curve", scale=0.8) == set()
