import pytest

from epc_hil.cli import main
from epc_hil.codec.database import DEFAULT_DBC, DEFAULT_MAPPING, load
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.errors import ConfigError
from epc_hil.plant.state import INPUT_NAMES

DEFAULT_TEXT = DEFAULT_MAPPING.read_text()


def mapping_with(tmp_path, old: str, new: str):
    assert old in DEFAULT_TEXT
    path = tmp_path / "mapping.toml"
    path.write_text(DEFAULT_TEXT.replace(old, new, 1))
    return path


def load_error(tmp_path, old: str, new: str) -> str:
    path = mapping_with(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load(DEFAULT_DBC, path)
    message = str(info.value)
    assert str(path) in message
    return message


def test_default_matrix_maps_every_input_onto_the_valve_command():
    matrix = load()
    assert tuple(b.name for b in matrix.inputs) == INPUT_NAMES
    assert {b.message for b in matrix.inputs} == {"EPC_ValveCmd"}
    assert all(m.e2e is not None for m in matrix.messages.values())
    assert matrix.command_timeout == 0.050




@pytest.mark.parametrize("old, new, words", [
    ('p_ch = { message = "EPC_Chamber"', 'p_ch = { message = "EPC_Pressure"', ["[signals] p_ch", "EPC_Pressure"]),
    ('signal = "P_CH"', 'signal = "P_CHAMBER"', ["[signals] p_ch", "P_CHAMBER", "EPC_Chamber"]),
    ('signal = "X_PST", unit = "mm"', 'signal = "P_CH", unit = "bar"', ["[signals] x_pst", "EPC_Chamber.P_CH", "p_ch"]),
    ('U_sup = {', 'U_supply = {', ["[signals] U_supply", "unknown"]),
    ('md_se = {', 'md_xx = {', ["[inputs] md_xx", "unknown"]),
    ('signal = "X_PST", unit = "mm"', 'signal = "X_PST", unit = "m"', ["[signals] x_pst", "'m'", "'mm'"]),
    ('unit = "bar", scale = 1e-5 }', 'unit = "bar", scale = 0 }', ["[signals] p_ch", "scale"]),
    ('crc = "Chamber_CRC"', 'crc = "Chamber_Counter"', ["[e2e] EPC_Chamber", "Chamber_Counter", "byte"]),
    ('crc = "Chamber_CRC"', 'crc = "Chamber_Sum"', ["[e2e] EPC_Chamber", "Chamber_Sum"]),
    ('command_timeout = 0.050', 'command_timeout = -1', ["command_timeout"]),
    ('HOST = 0xF9', 'BRIDGE = 0xF9', ["BRIDGE"]),
    ('[status]', '[statuses]', ["statuses", "unknown section"]),
    ('match_pgn = true', 'match_pgn = "yes"', ["[j1939] match_pgn"]),
    ('md_sl = { message = "EPC_ValveCmd", signal = "MD_SL", unit = "%", scale = 100.0 }', '',
     ["[inputs]", "md_sl", "not mapped"]),
    ('unit = "%", scale = 100.0 }', 'unit = "%", scale = 100.0, noise = 0.01 }', ["[inputs] md_sl", "noise"]),
])
def test_mapping_that_does_not_fit_the_dbc_is_rejected_naming_key_message_and_signal(tmp_path, old, new, words):
    message = load_error(tmp_path, old, new)
    for word in words:
        assert word in message


def test_plant_variable_mapped_twice_is_rejected(tmp_path):
    message = load_error(tmp_path, "[signals]", '[signals]\np_ch = { message = "EPC_Supply", signal = "P_SUP" }')
    assert "line" in message  # TOML refuses the second p_ch and says where


def moved(tmp_path, removed: str, old: str, new: str):
    """The default mapping without the ``removed`` line and with ``old`` replaced by ``new``."""
    assert removed in DEFAULT_TEXT and old in DEFAULT_TEXT
    path = tmp_path / "mapping.toml"
    path.write_text(DEFAULT_TEXT.replace(removed, "").replace(old, new))
    with pytest.raises(ConfigError) as info:
        load(DEFAULT_DBC, path)
    return str(info.value)


def test_message_carrying_commands_and_sensor_values_is_rejected(tmp_path):
    message = moved(tmp_path, 'event_id = { message = "EPC_Control", signal = "EventId" }',
                    'u_term_sl = { message = "EPC_Voltages", signal = "U_TERM_SL", unit = "V" }',
                    'u_term_sl = { message = "EPC_Control", signal = "EventId" }')
    assert "[signals] u_term_sl" in message and "EPC_Control" in message and "[control]" in message


def test_message_carrying_sensor_values_and_status_is_rejected(tmp_path):
    message = moved(tmp_path, 'T_ch = { message = "EPC_Chamber", signal = "T_CH", unit = "degC", offset = -273.15 }',
                    'overruns = { message = "EPC_Diag", signal = "OverrunCount" }',
                    'overruns = { message = "EPC_Chamber", signal = "T_CH" }')
    assert "[status] overruns" in message and "EPC_Chamber" in message and "[signals]" in message


def test_e2e_counter_or_crc_cannot_carry_a_plant_variable(tmp_path):
    message = load_error(tmp_path, 'overruns = { message = "EPC_Diag", signal = "OverrunCount" }',
                         'overruns = { message = "EPC_Diag", signal = "Diag_Counter" }')
    assert "[status] overruns" in message and "EPC_Diag.Diag_Counter" in message and "e2e" in message


def test_missing_files_are_named(tmp_path):
    with pytest.raises(ConfigError, match="nothere.dbc"):
        load(tmp_path / "nothere.dbc")
    with pytest.raises(ConfigError, match="nothere.toml"):
        load(None, tmp_path / "nothere.toml")
    broken = tmp_path / "broken.dbc"
    broken.write_text("BO_ this is not a DBC")
    with pytest.raises(ConfigError, match="broken.dbc"):
        load(broken)


def test_source_addresses_of_the_mapping_go_into_sent_identifiers(tmp_path):
    path = mapping_with(tmp_path, "EPC = 0x8C", "EPC = 0x8D")
    codec = PlantCodec(load(DEFAULT_DBC, path))
    assert all(box.arbitration_id & 0xFF == 0x8D for box in codec.transmitter.outboxes.values())
    assert codec.transmitter.outboxes["EPC_Chamber"].arbitration_id == 0x0CFF208D


def test_pgn_matching_refuses_a_dbc_where_two_messages_share_a_pgn(tmp_path):
    dbc = tmp_path / "two_tcus.dbc"
    text = DEFAULT_DBC.read_text()
    second = 'BO_ 2365526020 EPC_ValveCmd2: 8 TCU\n SG_ Spare : 0|8@1+ (1,0) [0|255] "" EPC\n\n'
    dbc.write_text(text.replace("BO_ 2365530252 EPC_Chamber", second + "BO_ 2365530252 EPC_Chamber", 1))
    with pytest.raises(ConfigError, match="EPC_ValveCmd and EPC_ValveCmd2 share PGN 0xFF10"):
        load(dbc, DEFAULT_MAPPING)


CHAMBER_E2E = 'EPC_Chamber = { profile = "P01", counter = "Chamber_Counter", crc = "Chamber_CRC", data_id = 0xFF20 }'
STATUS_E2E = 'EPC_Status = { profile = "P01", counter = "Status_Counter", crc = "Status_CRC", data_id = 0xFF2E }'


@pytest.mark.parametrize("old, new, words", [
    ('profile = "P01", counter = "Chamber_Counter"', 'profile = "P03", counter = "Chamber_Counter"',
     ["[e2e] EPC_Chamber.profile", "'P03'", "P01, P02, P05, P11, custom"]),
    ('profile = "P01", counter = "Chamber_Counter"', 'counter = "Chamber_Counter"', ["[e2e] EPC_Chamber", "profile"]),
    ("data_id = 0xFF20 }", "data_id = 0x10000 }", ["[e2e] EPC_Chamber.data_id", "0x0..0xFFFF", "65536"]),
    ("data_id = 0xFF20 }", 'data_id = 0xFF20, data_id_mode = "nibble" }', ["[e2e] EPC_Chamber.data_id", "0xFFF"]),
    ("data_id = 0xFF20 }", 'data_id = 0x20, data_id_mode = "high" }',
     ["[e2e] EPC_Chamber.data_id_mode", "'high'", "both, alt, low, nibble"]),
    ("data_id = 0xFF20 }", "data_id = 0xFF20, max_delta = 2 }",
     ["[e2e] EPC_Chamber", "'max_delta'", "P01", "max_delta_counter_init"]),
    ("data_id = 0xFF20 }", "data_id = 0xFF20, max_delta_counter_init = 15 }",
     ["[e2e] EPC_Chamber.max_delta_counter_init", "0..14"]),
    ('profile = "P01", counter = "Chamber_Counter"', 'profile = "P05", counter = "Chamber_Counter"',
     ["[e2e] EPC_Chamber.crc", "two whole bytes"]),
    ('profile = "P01", counter = "Chamber_Counter"', 'profile = "P11", counter = "Chamber_Counter"', None),
    ("data_id = 0xFF20 }", 'data_id = 0xFF20, max_delta_counter_init = 2, sync_counter_init = 3 }', None),
    ('profile = "P01", counter = "Chamber_Counter", crc = "Chamber_CRC", data_id = 0xFF20 }',
     'profile = "P11", counter = "Chamber_Counter", crc = "Chamber_CRC", data_id = 0x123, data_id_mode = "alt" }',
     ["[e2e] EPC_Chamber.data_id_mode", "P11", "both, nibble"]),
    ('profile = "P01", counter = "Chamber_Counter", crc = "Chamber_CRC", data_id = 0xFF20 }',
     'profile = "P02", counter = "Chamber_Counter", crc = "Chamber_CRC", data_id_list = [1, 2, 3] }',
     ["[e2e] EPC_Chamber.data_id_list", "16 integers"]),
    ('profile = "P01", counter = "Chamber_Counter", crc = "Chamber_CRC", data_id = 0xFF20 }',
     'profile = "custom", counter = "Chamber_Counter", crc = "Chamber_CRC", data_id = 1, data_id_mode = "both", '
     'init = 0, xorout = 0, counter_max = 15 }', ["[e2e] EPC_Chamber.polynomial", "missing"]),
    ('profile = "P01", counter = "Chamber_Counter", crc = "Chamber_CRC", data_id = 0xFF20 }',
     'profile = "custom", counter = "Chamber_Counter", crc = "Chamber_CRC", data_id = 1, data_id_mode = "both", '
     'polynomial = 0x2F, init = 0, xorout = 0, counter_max = 31 }',
     ["[e2e] EPC_Chamber.counter", "EPC_Chamber.Chamber_Counter", "4 bit(s)", "too short", "0..31", "needs 5"]),
])
def test_an_e2e_entry_that_does_not_fit_is_refused_naming_the_key_and_what_is_allowed(tmp_path, old, new, words):
    if words is None:  # a well-formed variant: it loads
        assert load(DEFAULT_DBC, mapping_with(tmp_path, CHAMBER_E2E, CHAMBER_E2E.replace(old, new))) is not None
        return
    message = load_error(tmp_path, CHAMBER_E2E, CHAMBER_E2E.replace(old, new))
    assert "\n" not in message
    for word in words:
        assert word in message, message


def test_nibble_mode_is_refused_where_another_signal_holds_the_nibble(tmp_path):
    message = load_error(tmp_path, STATUS_E2E, STATUS_E2E.replace("data_id = 0xFF2E", 'data_id = 0x2E, data_id_mode = "nibble"'))
    assert "[e2e] EPC_Status.data_id_mode" in message and "bits 12..15" in message and "RunState" in message


def test_a_counter_signal_too_short_for_the_profiles_range_is_refused(tmp_path):
    dbc = tmp_path / "short_counter.dbc"
    text = DEFAULT_DBC.read_text()
    assert " SG_ Chamber_Counter : 8|4@1+ (1,0) [0|14]" in text
    dbc.write_text(text.replace(" SG_ Chamber_Counter : 8|4@1+ (1,0) [0|14]", " SG_ Chamber_Counter : 8|3@1+ (1,0) [0|7]"))
    with pytest.raises(ConfigError) as info:
        load(dbc, DEFAULT_MAPPING)
    message = str(info.value)
    for word in (str(DEFAULT_MAPPING), "[e2e] EPC_Chamber.counter", "3 bit(s)", "too short", "P01", "0..14", "needs 4"):
        assert word in message, message


def test_the_default_matrix_is_profile_1_with_data_id_mode_both_and_the_pgn_as_data_id():
    matrix = load()
    for m in matrix.messages.values():
        assert (m.e2e.profile, m.e2e.data_id, m.e2e.modulus) == ("P01", m.pgn, 15)
        assert m.e2e.mode == 0 and m.e2e.check.max_delta == 1  # E2E_P01_DATAID_BOTH, MaxDeltaCounterInit 1


@pytest.mark.parametrize("command", [["run"], ["ecu", "--setpoint", "10"]])
def test_a_bad_e2e_entry_stops_the_emulator_and_the_ecu_before_their_bus_opens(tmp_path, capsys, command):
    path = mapping_with(tmp_path, CHAMBER_E2E, CHAMBER_E2E.replace('"P01"', '"P4"'))
    # The bus named would not open: the mapping's error comes first, in one line.
    assert main([*command, "-i", "socketcan", "-c", "no-such-can9", "--mapping", str(path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{path}: [e2e] EPC_Chamber.profile: unknown profile 'P4'" in err
    assert "cannot open the CAN bus" not in err


def test_a_matrix_is_laid_out_once_per_version_of_its_dbc_and_its_mapping(tmp_path):
    dbc, mapping = tmp_path / "epc.dbc", tmp_path / "mapping.toml"
    dbc.write_text(DEFAULT_DBC.read_text())
    mapping.write_text(DEFAULT_TEXT)
    first = load(dbc, mapping)
    assert load(dbc, mapping) is first  # shared: Matrix is frozen
    mapping.write_text(DEFAULT_TEXT.replace("command_timeout = 0.050", "command_timeout = 0.080", 1))
    assert load(dbc, mapping).command_timeout == 0.080 and first.command_timeout == 0.050
    dbc.write_text(DEFAULT_DBC.read_text().replace("BO_ 2566860684 EPC_Diag: 8 EPC", "BO_ 2566860684 EPC_Diags: 8 EPC"))
    with pytest.raises(ConfigError, match="EPC_Diag"):  # the mapping names a message the new DBC lacks
        load(dbc, mapping)
