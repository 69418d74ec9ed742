"""J1939 in scenario runs offline and closed loop, and in campaigns: a file that reads the
emulator's DM1 (or says ``network = true``, or is run with ``--network``) runs with the
actuator, and the reference ECU, as J1939 nodes, as a live run has them."""

import dataclasses
from pathlib import Path

import can
import numpy as np
import pytest

import epc_hil.emulator
from epc_hil.campaigns import execute
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.campaigns.format import parse_campaign
from epc_hil.cli import main
from epc_hil.errors import ConfigError
from epc_hil.paths import SCENARIOS_DIR
from epc_hil.scenarios.format import load_scenario, parse_scenario
from epc_hil.scenarios.report import summary_lines
from epc_hil.scenarios.runner import run_scenario

EXAMPLE = SCENARIOS_DIR / "power-stage-shorted-ecu.toml"
COIL = {"name": "coil", "description": "d", "duration": 0.3,
        "commands": [{"at": 0.0, "md_sl": 0.0}],
        "events": [{"id": "coil", "at": 0.1, "apply": "valve.coil_open", "valve": "sl"}]}
DTC = {"name": "in DM1", "after": "coil", "within": 0.005, "hold": True,
       "eventually": "dm1.520200.5 == 1 and dm1.count == 1"}


def test_the_closed_loop_example_passes_with_its_nodes_and_fails_without_them():
    scenario = load_scenario(EXAMPLE)
    assert scenario.network
    outcome = run_scenario(scenario)
    assert outcome.passed, "\n".join(summary_lines(outcome))
    # Without the nodes DM1 reads 0, and the ECU, hearing of no fault, moves the valves again.
    without = run_scenario(dataclasses.replace(scenario, network=False))
    failed = {v.name for v in without.verdicts if not v.passed}
    assert any("DM1 holds SPN 520201 FMI 3" in name for name in failed)
    assert any("every valve off" in name for name in failed)


def test_an_offline_scenario_reading_dm1_runs_with_the_node_and_sees_the_dtc_at_once():
    scenario = parse_scenario({**COIL, "expect": [DTC, {"name": "none before", "for": 0.1, "always": "dm1.count == 0"}]},
                              Path("coil.toml"))
    assert scenario.network and scenario.ecu is None
    outcome = run_scenario(scenario)
    assert outcome.passed, "\n".join(summary_lines(outcome))
    (in_dm1, _) = outcome.verdicts
    assert in_dm1.t == pytest.approx(0.1, abs=1.5e-3)


def test_the_network_key_is_a_boolean_off_by_default_and_cannot_be_off_for_a_file_reading_dm1():
    assert not parse_scenario({**COIL, "expect": [{"always": "x_pst >= 0"}]}, Path("a.toml")).network
    assert parse_scenario({**COIL, "network": True, "expect": [{"always": "x_pst >= 0"}]}, Path("a.toml")).network
    with pytest.raises(ConfigError, match=r"^a.toml: network: 'yes' is not true or false$"):
        parse_scenario({**COIL, "network": "yes"}, Path("a.toml"))
    with pytest.raises(ConfigError, match=r"^a.toml: network: false, but a condition reads dm1.520200.5"):
        parse_scenario({**COIL, "network": False, "expect": [DTC]}, Path("a.toml"))
    with pytest.raises(ConfigError, match=r"^a.toml: network: false, but a condition reads dm1.count"):
        parse_scenario({**COIL, "network": False, "events": [*COIL["events"], {"when": "dm1.count > 0",
                        "apply": "sensor.offset", "signal": "p_ch", "offset": 1.0}]}, Path("a.toml"))


def test_scenarios_run_network_gives_every_file_the_nodes(tmp_path, monkeypatch):
    made = []

    class Spy(epc_hil.emulator.Emulator):
        def __init__(self, *args, **kwargs):
            made.append(kwargs["network"])
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(epc_hil.emulator, "Emulator", Spy)
    plain = SCENARIOS_DIR / "valve-coil-open.toml"
    assert main(["scenarios", "run", str(plain)]) == 0
    assert main(["scenarios", "run", "--network", str(plain)]) == 0
    assert main(["scenarios", "run", str(EXAMPLE)]) == 0
    assert made == [False, True, True]


def test_a_mapping_without_the_actuators_name_is_refused_when_the_node_is_asked_for(tmp_path):
    from epc_hil.codec.database import load

    matrix = dataclasses.replace(load(), j1939={})  # as a mapping without [j1939.name] gives it
    with pytest.raises(ConfigError, match="no \\[j1939.name\\] entry"):
        run_scenario(load_scenario(EXAMPLE), matrix=matrix)


def test_a_campaign_over_the_example_runs_each_variant_with_the_nodes():
    campaign = parse_campaign({"name": "dtc", "description": "d", "scenarios": ["../power-stage-shorted-ecu.toml"],
                               "vary": [{"key": "ecu.step[0].setpoint_mm", "values": [8.0, 10.0]}]},
                              SCENARIOS_DIR / "campaigns" / "dtc.toml")
    outcomes = [execute.run_one(spec) for spec in campaign.runs]
    assert len(outcomes) == 2 and all(o.passed for o in outcomes), [summary_lines(o) for o in outcomes]


def test_an_ecu_that_falls_silent_in_a_network_run_is_one_command_timeout():
    """Simulated time starts once the actuator has claimed its address, a quarter second after
    the bus's: the command timeout runs on the bus's clock alone, so one silence counts once."""
    scenario = parse_scenario({**COIL, "events": [], "duration": 1.0, "network": True,
                               "expect": [{"always": "x_pst >= 0"}]}, Path("silent.toml"))
    with epc_hil.emulator.Emulator(None, scenario=scenario, network=scenario.network) as emulator:
        ecu, tap = EcuCodec(emulator.matrix), can.Bus(interface="virtual", channel=emulator.channel)

        def commands_until_0_6_s(e):
            t = e.loop.clock.deadline
            if t < 0.6:
                for frame in ecu.frames_due(t, np.array([0.3, 0.0, 0.0, 0.0])):
                    tap.send(frame)
            while tap.recv(timeout=0) is not None:
                pass

        try:
            emulator.run_scenario(each_period=commands_until_0_6_s)
        finally:
            tap.shutdown()
        summary = emulator.summary()
    assert summary["j1939"]["address_claims"] == 1 and summary["frames_in"]["ok"] > 100
    assert summary["command_timeouts"] == 1
