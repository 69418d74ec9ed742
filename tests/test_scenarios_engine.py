"""The timeline engine against a stand-in plant and codec: what fires when, what faults touch."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from epc_hil.errors import ConfigError
from epc_hil.plant import params as P
from epc_hil.plant.params import load_params
from epc_hil.plant.state import D_NOMINAL, M_CH, N_SIGNALS, P_CH, P_SUP, SIGNAL_NAMES, U_SUP, X_PST
from epc_hil.scenarios.engine import ScenarioRun
from epc_hil.scenarios.faults import GROUPS
from epc_hil.scenarios.format import parse_scenario

DT = 1e-3
P_BASE = load_params().p


class RampPlant:
    """A plant whose chamber pressure rises by 1 bar/s and piston by 10 mm/s: enough to see
    conditions come true at known times."""

    def __init__(self):
        self.p = P_BASE.copy()
        self.t, self.x = 0.0, np.zeros(16)

    def reset(self, x0, t0=0.0):
        self.x, self.t = np.array(x0, float), t0

    def advance(self, u, d, dt):
        self.x[P_CH] += 1e5 * dt
        self.x[X_PST] += 0.010 * dt
        self.t += dt

    def signals(self, u, d):
        s = np.zeros(N_SIGNALS)
        s[SIGNAL_NAMES.index("p_ch")] = self.x[P_CH]
        s[SIGNAL_NAMES.index("x_pst")] = self.x[X_PST]
        s[-len(d):] = d  # the disturbances as sensed
        return s


class Codec:
    """The plant side of the codec as the engine uses it: duties, messages, transmit settings."""

    sent_messages = frozenset({"EPC_Chamber", "EPC_Supply", "EPC_Diag"})

    def __init__(self, duties=(0.0, 0.0, 0.0, 0.0)):
        self.duties = np.array(duties, float)
        self.tx = {}

    def command(self, t):
        return self.duties, False

    def message_of(self, frame):
        return frame.name

    def apply_tx(self, settings):
        self.tx = {k: dict(v) for k, v in settings.items()}


def scenario(events=(), expect=(), duration=1.0, **extra):
    data = {"name": "t", "description": "test", "duration": duration, "events": list(events),
            "expect": list(expect), **extra}
    return parse_scenario(data, Path("t.toml"))


def run(s, until, codec=None, frames=lambda t: []):
    """Drive ``s`` as the period loop does up to ``until``; the run, the plant and what was sent."""
    plant, codec, d = RampPlant(), codec or Codec(), D_NOMINAL.copy()
    r = ScenarioRun(s)
    r.start(plant, codec, d)
    sent, sensed = [], []
    while plant.t <= until + 1e-9:
        t, u = plant.t, codec.command(plant.t)[0]
        if t >= r.next_step:
            r.step(t, d)
        sensed.append((t, r.sense(t, plant.signals(u, d), u)))
        due = frames(t)
        sent.append((t, r.transmit(t, due) if r.transmits else due))
        plant.advance(u, d, DT)
    return SimpleNamespace(run=r, plant=plant, codec=codec, d=d, sent=sent, sensed=sensed)


def test_a_timed_fault_acts_from_its_time_and_clears_after_its_duration():
    out = run(scenario([{"id": "dip", "at": 0.1, "duration": 0.05, "apply": "electric.supply_voltage", "to": 12.0}]), 0.12)
    assert out.d[U_SUP] == 12.0
    assert out.run.fault_bits == 1 << GROUPS.index("electric")
    out = run(scenario([{"id": "dip", "at": 0.1, "duration": 0.05, "apply": "electric.supply_voltage", "to": 12.0}]), 0.2)
    assert out.d[U_SUP] == D_NOMINAL[U_SUP] and out.run.fault_bits == 0
    (on, off) = out.run.records
    assert (on.action, on.t, off.action, off.t) == ("apply", pytest.approx(0.1), "expire", pytest.approx(0.15))
    assert "after 0.05 s" in str(off)


def test_a_condition_trigger_fires_at_the_boundary_after_it_first_holds():
    out = run(scenario([{"id": "x", "when": "x_pst > 0.000505", "apply": "valve.stuck_open", "valve": "sl"}]), 0.2)
    (record,) = out.run.records
    # x_pst = 0.010 m/s * t passes 0.505 mm after t = 0.0505 s: seen at 0.051, fired at 0.052.
    assert record.t == pytest.approx(0.052)
    assert record.cause == "when x_pst > 0.000505"
    assert out.plant.p[P.valve_index(0, P.STUCK)] == 1.0


def test_a_clear_event_restores_the_fault_free_parameters():
    events = [{"id": "R", "at": 0.01, "apply": "valve.shorted_turns", "valve": "bl", "resistance_factor": 0.5},
              {"at": 0.02, "clear": "R"}]
    r_bl = P.valve_index(1, P.R)
    assert run(scenario(events), 0.015).plant.p[r_bl] == pytest.approx(0.5 * P_BASE[r_bl])
    out = run(scenario(events), 0.03)
    assert out.plant.p[r_bl] == P_BASE[r_bl]
    assert [r.action for r in out.run.records] == ["apply", "clear"]


def test_faults_compose_in_the_order_applied():
    events = [{"at": 0.0, "apply": "pneumatic.supply_pressure", "to": 8e5},
              {"at": 0.1, "apply": "pneumatic.supply_pressure", "to": 6e5, "ramp": 0.2}]
    assert run(scenario(events), 0.2).d[P_SUP] == pytest.approx(7e5)


def test_sensor_faults_change_what_the_ecu_is_told_not_the_plant():
    out = run(scenario([{"at": 0.1, "apply": "sensor.stuck", "signal": "p_ch"}]), 0.3)
    t, sensed = out.sensed[-1]
    # The engaged chamber starts at ambient, 1 bar, and the stand-in plant adds 1 bar/s.
    assert sensed[SIGNAL_NAMES.index("p_ch")] == pytest.approx(1.1e5)
    assert out.plant.x[P_CH] == pytest.approx(1.3e5 + 1e5 * DT)


def test_bus_faults_drop_delay_and_set_the_codecs_transmit_settings():
    events = [{"at": 0.0, "apply": "bus.drop", "message": "EPC_Chamber", "every": 2},
              {"id": "late", "at": 0.0, "apply": "bus.delay", "message": "EPC_Supply", "delay": 0.0025},
              {"at": 0.0, "apply": "bus.counter", "message": "EPC_Diag", "mode": "freeze"},
              {"at": 0.004, "clear": "late"}]
    frames = lambda t: [SimpleNamespace(name="EPC_Chamber", t=t), SimpleNamespace(name="EPC_Supply", t=t)]
    out = run(scenario(events), 0.006, frames=frames)
    names = [[(f.name, round(f.t, 4)) for f in batch] for _, batch in out.sent]
    assert names[0] == [("EPC_Chamber", 0.0)]
    assert names[1] == []
    assert names[2] == [("EPC_Chamber", 0.002)]
    assert names[3] == [("EPC_Supply", 0.0)]
    # The delay cleared at 4 ms: the frames it still held go out then, none is lost.
    assert names[4] == [("EPC_Supply", 0.001), ("EPC_Supply", 0.002), ("EPC_Supply", 0.003),
                        ("EPC_Chamber", 0.004), ("EPC_Supply", 0.004)]
    assert out.codec.tx == {"EPC_Diag": {"counter": "freeze"}}
    assert out.run.fault_bits == 1 << GROUPS.index("bus")


def test_a_host_trigger_fires_its_event_at_the_next_boundary():
    s = scenario([{"trigger": 7, "apply": "mechanic.friction", "factor": 3.0}])
    plant, codec, d = RampPlant(), Codec(), D_NOMINAL.copy()
    r = ScenarioRun(s)
    r.start(plant, codec, d)
    r.step(0.0, d)
    r.trigger(0.0, 7)
    assert plant.p[P.MU_PST] == P_BASE[P.MU_PST]
    r.step(0.001, d)
    assert plant.p[P.MU_PST] == pytest.approx(3 * P_BASE[P.MU_PST])
    assert r.records[0].cause == "on host trigger 7"


def test_every_event_reaches_the_callback_and_the_log(caplog):
    seen = []
    s = scenario([{"id": "leak", "at": 0.0, "apply": "pneumatic.chamber_leak", "diameter": 5e-4}])
    r = ScenarioRun(s, on_event=seen.append)
    d = D_NOMINAL.copy()
    with caplog.at_level("INFO", logger="epc_hil.scenarios"):
        r.start(RampPlant(), Codec(), d)
        r.step(0.0, d)
    assert [e.id for e in seen] == ["leak"]
    assert "leak (pneumatic.chamber_leak: diameter=0.0005) at 0 s" in caplog.text


def test_start_sets_the_named_state_and_recomputes_the_gas_mass_of_a_changed_pressure():
    s = scenario(start={"case": "disengaged", "states": {"p_ch": 3e5}, "disturbances": {"T_amb": 300.0}})
    plant, d = RampPlant(), D_NOMINAL.copy()
    ScenarioRun(s).start(plant, Codec(), d)
    assert plant.x[P_CH] == 3e5 and plant.x[X_PST] == pytest.approx(0.01543)
    volume = P_BASE[P.V_D] + plant.x[X_PST] * P_BASE[P.A_PST]
    assert plant.x[M_CH] * P_BASE[P.R_GAS] * 300.0 / volume == pytest.approx(3e5)
    assert d[4] == 300.0


def test_faults_are_checked_against_the_plant_and_the_bus_before_the_first_period():
    with pytest.raises(ConfigError, match=r"t.toml: events\[0\].stroke: .*beyond the full stroke"):
        ScenarioRun(scenario([{"at": 0.1, "apply": "valve.stuck_at", "valve": "sl", "stroke": 0.01}])).start(
            RampPlant(), Codec(), D_NOMINAL.copy())
    with pytest.raises(ConfigError, match=r"events\[0\].message: 'EPC_Nothing' is not a message"):
        ScenarioRun(scenario([{"at": 0.1, "apply": "bus.stop", "message": "EPC_Nothing"}])).start(
            RampPlant(), Codec(), D_NOMINAL.copy())
