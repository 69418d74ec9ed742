import tomllib
from pathlib import Path

import pytest

from epc_hil.errors import ConfigError
from epc_hil.scenarios.format import load_scenario, parse_scenario

FILE = Path("scenarios/test.toml")


def minimal(**extra):
    return {"name": "t", "description": "a test", "duration": 1.0, **extra}


def fails(data, key, message):
    with pytest.raises(ConfigError) as err:
        parse_scenario(data, FILE)
    text = str(err.value)
    assert text.startswith(f"{FILE}: {key}:"), text
    assert message in text, text


def test_a_complete_file_reads_into_events_and_expectations(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('''
name = "leak"
description = "A leak while the clutch is held open."
duration = 0.5
[start]
case = "disengaged"
disturbances = { U_sup = 20.0 }
[[commands]]
at = 0.0
md_sl = 0.5
[[events]]
id = "leak"
at = 0.1
apply = "pneumatic.chamber_leak"
diameter = 0.001
duration = 0.2
[[events]]
when = "p_ch < 3e5"
apply = "sensor.offset"
signal = "p_ch"
offset = 1e4
[[expect]]
after = "leak"
within = 0.3
eventually = "p_ch < 3.5e5"
''')
    s = load_scenario(path)
    assert (s.name, s.duration, s.period, s.start.case) == ("leak", 0.5, 1e-3, "disengaged")
    assert s.start.d[0] == 20.0 and s.start.d[1] == 9.5e5
    assert s.commands[0][1].tolist() == [0.5, 0.0, 0.0, 0.0]
    leak, offset = s.events
    assert (leak.id, leak.at, leak.duration, leak.params) == ("leak", 0.1, 0.2, {"diameter": 0.001})
    assert offset.when.text == "p_ch < 3e5" and offset.id == "sensor.offset@1"
    assert s.expectations[0].kind == "eventually" and s.expectations[0].name == "eventually p_ch < 3.5e5"
    assert s.groups == ("pneumatic", "sensor")


def test_unreadable_and_malformed_files_name_the_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ConfigError, match=f"{bad}: not valid TOML"):
        load_scenario(bad)


def test_unknown_fault_is_named():
    fails(minimal(events=[{"at": 0.1, "apply": "valve.melted", "valve": "sl"}]), "events[0].apply", "unknown fault 'valve.melted'")


def test_missing_fault_parameter_is_named():
    fails(minimal(events=[{"at": 0.1, "apply": "sensor.offset", "signal": "p_ch"}]), "events[0].offset", "missing parameter")


def test_impossible_values_are_named():
    fails(minimal(events=[{"at": 0.1, "apply": "pneumatic.chamber_leak", "diameter": -1e-3}]), "events[0].diameter", "outside")
    fails(minimal(events=[{"at": 2.0, "apply": "valve.stuck_open", "valve": "sl"}]), "events[0].at", "after the end of the run")
    fails(minimal(commands=[{"at": 0.0, "md_sl": 1.2}]), "commands[0].md_sl", "not a duty cycle")
    fails(minimal(expect=[{"from": 1.0, "never": "x_pst > 0.02"}]), "expect[0].from", "not before the end")
    fails(minimal(duration=-1.0), "duration", "must be >")
    fails(minimal(start={"disturbances": {"p_sup": 0.0}}), "start.disturbances.p_sup", "must be >")
    fails(minimal(events=[{"at": 0.1, "apply": "valve.slow", "valve": "sl", "added_damping": 10, "duration": 0}]),
          "events[0].duration", "must be >")


def test_undefined_variable_in_a_condition_is_named():
    fails(minimal(events=[{"when": "x_piston > 0.01", "apply": "valve.stuck_open", "valve": "sl"}]),
          "events[0].when", "undefined variable 'x_piston'")
    fails(minimal(expect=[{"never": "x_pst > 0.021 and pch > 0"}]), "expect[0].never", "undefined variable 'pch'")


def test_unknown_keys_are_named_everywhere():
    fails(minimal(durations=1.0), "durations", "unknown key")
    fails(minimal(start={"case": "engaged", "x0": 1}), "start.x0", "unknown key")
    fails(minimal(start={"states": {"p_chamber": 1e5}}), "start.states.p_chamber", "unknown key")
    fails(minimal(commands=[{"at": 0.0, "md_xx": 1.0}]), "commands[0].md_xx", "unknown key")
    fails(minimal(expect=[{"never": "x_pst > 0.02", "within": 0.1}]), "expect[0].within", "only for 'eventually'")


def test_unknown_initial_state_is_named():
    fails(minimal(start={"case": "half-open"}), "start.case", "not a named initial state")


def test_an_event_needs_one_trigger_and_one_action():
    fails(minimal(events=[{"apply": "valve.stuck_open", "valve": "sl"}]), "events[0]", "exactly one of 'at'")
    fails(minimal(events=[{"at": 0.1, "when": "t > 0", "apply": "valve.stuck_open", "valve": "sl"}]), "events[0]", "exactly one of 'at'")
    fails(minimal(events=[{"at": 0.1}]), "events[0]", "exactly one of 'apply' and 'clear'")
    fails(minimal(events=[{"trigger": 300, "apply": "valve.stuck_open", "valve": "sl"}]), "events[0].trigger", "0..255")


def test_clear_and_expectation_anchors_must_name_events():
    fails(minimal(events=[{"at": 0.1, "clear": "nothing"}]), "events[0].clear", "not the id of an event that applies")
    fails(minimal(expect=[{"after": "nothing", "within": 0.1, "eventually": "t > 0"}]), "expect[0].after", "not the id")
    fails(minimal(events=[{"id": "a", "at": 0.1, "apply": "valve.stuck_open", "valve": "sl"},
                          {"id": "a", "at": 0.2, "apply": "valve.stuck_open", "valve": "bl"}]), "events[1].id", "used twice")


def test_eventually_needs_a_deadline_and_one_kind_per_expectation():
    fails(minimal(expect=[{"eventually": "p_ch > 2e5"}]), "expect[0].within", "needs a deadline")
    fails(minimal(expect=[{"always": "p_ch > 0", "never": "p_ch < 0"}]), "expect[0]", "exactly one of")
    fails(minimal(expect=[{"eventually": "p_ch > 2e5", "within": 0.5, "for": 0.2}]), "expect[0].within", "ends after the window")


def test_commands_must_come_in_time_order():
    fails(minimal(commands=[{"at": 0.2, "md_sl": 1.0}, {"at": 0.1, "md_sl": 0.0}]), "commands[1].at", "does not come after")


def test_an_ecu_section_is_the_reference_ecus_program():
    s = parse_scenario(minimal(ecu={"step": [{"at": 0.05, "setpoint_mm": 12.0}, {"at": 0.5, "shift": True}],
                                    "shift": {"x_kiss_mm": 6.0}}), FILE)
    steps, shift = s.ecu
    assert [(st.at, st.x_set) for st in steps] == [(0.05, pytest.approx(0.012)), (0.5, None)]
    assert shift.x_kiss == pytest.approx(0.006)


def test_a_bad_ecu_program_is_named():
    with pytest.raises(ConfigError, match=r"test.toml: ecu: step\[0\].setpoint_mm must be >= 0"):
        parse_scenario(minimal(ecu={"step": [{"at": 0.0, "setpoint_mm": -1.0}]}), FILE)
    fails(minimal(ecu={"step": [{"at": 0.0, "setpoint_mm": 1.0}]}, commands=[{"at": 0.0}]), "ecu", "no [[commands]]")


def test_a_start_state_without_physical_sense_is_named():
    fails(minimal(start={"states": {"p_ch": -1e5}}), "start.states.p_ch", "must be >")


def test_the_example_of_the_format_reference_is_a_valid_scenario():
    text = (Path(__file__).resolve().parents[1] / "docs" / "scenarios.md").read_text()
    s = parse_scenario(tomllib.loads(text.split("```toml")[1].split("```")[0]), Path("docs/scenarios.md"))
    assert [e.id for e in s.events] == ["p-sensor", "clear@1"]
    assert [x.kind for x in s.expectations] == ["eventually", "never"]
