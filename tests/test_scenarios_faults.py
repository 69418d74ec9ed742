import math
from types import SimpleNamespace

import numpy as np
import pytest

from epc_hil.plant import params as P
from epc_hil.plant.params import load_params
from epc_hil.plant.state import D_NOMINAL, N_SIGNALS, P_SUP, SIGNAL_NAMES, T_AMB, U_SUP, VALVES
from epc_hil.scenarios.faults import FAULTS, FaultContext, FaultParamError

P_BASE = load_params().p


def context(**kw):
    return FaultContext(d=D_NOMINAL.copy(), p=P_BASE.copy(), p_base=P_BASE, message_of=lambda f: f.name, **kw)


def at(valve, field):
    return P.valve_index(VALVES.index(valve), field)


def act(kind, ctx=None, t=0.0, t0=0.0, **params):
    """Apply fault ``kind`` at ``t0`` and let it act on a fresh period at ``t``."""
    ctx = ctx or context()
    fault = FAULTS[kind].make(params)
    fault.validate(ctx)
    fault.start(ctx, t0)
    fault.model(ctx, t)
    return ctx, fault


def test_every_fault_group_of_the_status_bit_field_has_faults():
    groups = {k.group for k in FAULTS.values()}
    assert groups == {"valve", "pneumatic", "electric", "mechanic", "sensor", "bus", "temperature"}


# ---- valves ----


def test_stuck_open_holds_the_armature_at_full_stroke():
    ctx, _ = act("valve.stuck_open", valve="bl")
    assert ctx.p[at("bl", P.STUCK)] == 1.0
    assert ctx.p[at("bl", P.X_STUCK)] == P_BASE[at("bl", P.X_LIM2)]
    assert ctx.p[at("sl", P.STUCK)] == 0.0


def test_stuck_closed_holds_the_armature_on_its_seat():
    ctx, _ = act("valve.stuck_closed", valve="se")
    assert (ctx.p[at("se", P.STUCK)], ctx.p[at("se", P.X_STUCK)]) == (1.0, 0.0)


def test_stuck_at_a_stroke_beyond_full_stroke_is_rejected():
    ctx, _ = act("valve.stuck_at", valve="sl", stroke=0.0002)
    assert ctx.p[at("sl", P.X_STUCK)] == 0.0002
    with pytest.raises(FaultParamError, match="beyond the full stroke") as err:
        act("valve.stuck_at", valve="sl", stroke=0.05)
    assert err.value.key == "stroke"


def test_power_stage_faults_set_the_plant_mode():
    assert act("valve.power_stage", valve="sl", mode="shorted")[0].p[at("sl", P.PWS_MODE)] == P.PWS_SHORTED
    assert act("valve.power_stage", valve="be", mode="open")[0].p[at("be", P.PWS_MODE)] == P.PWS_OPEN
    assert act("valve.coil_open", valve="bl")[0].p[at("bl", P.PWS_MODE)] == P.PWS_OPEN


def test_shorted_turns_lower_the_coil_resistance_and_compose():
    ctx, _ = act("valve.shorted_turns", valve="sl", resistance_factor=0.5)
    act("valve.shorted_turns", ctx, valve="sl", resistance_factor=0.5)
    assert ctx.p[at("sl", P.R)] == pytest.approx(0.25 * P_BASE[at("sl", P.R)])
    assert ctx.p[at("bl", P.R)] == P_BASE[at("bl", P.R)]


def test_slow_valve_adds_armature_damping():
    ctx, _ = act("valve.slow", valve="be", added_damping=120.0)
    assert ctx.p[at("be", P.K)] == pytest.approx(P_BASE[at("be", P.K)] + 120.0)


def test_clogged_valve_lowers_its_flow_coefficient():
    ctx, _ = act("valve.clogged", valve="bl", alpha_factor=0.25)
    assert ctx.p[at("bl", P.ALPHA)] == pytest.approx(0.25 * P_BASE[at("bl", P.ALPHA)])


# ---- pneumatics, electrics, mechanics, temperature ----


def test_supply_pressure_ramps_linearly_from_its_value_at_onset():
    ctx = context()
    act("pneumatic.supply_pressure", ctx, t=0.5, t0=0.4, to=5e5, ramp=0.2)
    assert ctx.d[P_SUP] == pytest.approx((9.5e5 + 5e5) / 2)
    assert act("pneumatic.supply_pressure", context(), t=0.9, t0=0.4, to=5e5, ramp=0.2)[0].d[P_SUP] == 5e5


def test_supply_pressure_step_and_loss_of_supply():
    assert act("pneumatic.supply_pressure", to=6.5e5)[0].d[P_SUP] == 6.5e5
    assert act("pneumatic.supply_pressure", to=1e5)[0].d[P_SUP] == 1e5


def test_chamber_leak_opens_an_orifice_of_the_given_diameter():
    ctx, _ = act("pneumatic.chamber_leak", diameter=0.001)
    assert ctx.p[P.A_LEAK] == pytest.approx(0.6 * math.pi * 0.001**2 / 4)
    ctx, _ = act("pneumatic.chamber_leak", diameter=0.001, discharge=1.0)
    assert ctx.p[P.A_LEAK] == pytest.approx(math.pi * 0.001**2 / 4)


def test_blocked_exhaust_stops_the_flow_of_both_exhaust_valves_only():
    ctx, _ = act("pneumatic.blocked_exhaust")
    assert ctx.p[at("se", P.ALPHA)] == ctx.p[at("be", P.ALPHA)] == 0.0
    assert ctx.p[at("sl", P.ALPHA)] == P_BASE[at("sl", P.ALPHA)]
    one, _ = act("pneumatic.blocked_exhaust", valve="be")
    assert one.p[at("se", P.ALPHA)] == P_BASE[at("se", P.ALPHA)]


def test_voltage_dip_ramp_starts_where_an_earlier_fault_left_the_supply():
    ctx = context()
    act("electric.supply_voltage", ctx, to=20.0)
    act("electric.supply_voltage", ctx, t=1.0, t0=0.0, to=12.0, ramp=2.0)
    assert ctx.d[U_SUP] == pytest.approx(16.0)


def test_worn_clutch_and_raised_friction_scale_the_plant():
    assert act("mechanic.load_curve", scale=0.8)[0].p[P.LOAD_SCALE] == pytest.approx(0.8)
    assert act("mechanic.friction", factor=2.0)[0].p[P.MU_PST] == pytest.approx(2 * P_BASE[P.MU_PST])


def test_ambient_temperature_beyond_the_ic2_limit():
    assert act("temperature.ambient", to=413.0)[0].d[T_AMB] == 413.0
    assert "393 K" in FAULTS["temperature.ambient"].doc


# ---- sensors ----


def sensed(kind, values, times=None, **params):
    """Readings of p_ch through the fault, one per element of ``values``."""
    ctx, fault = act(kind, signal="p_ch", **params)
    out = []
    for k, v in enumerate(values):
        s = np.zeros(N_SIGNALS)
        s[SIGNAL_NAMES.index("p_ch")] = v
        fault.sense(s, times[k] if times else 0.0)
        out.append(s[SIGNAL_NAMES.index("p_ch")])
    return out


def test_stuck_sensor_holds_the_reading_it_had_when_struck():
    assert sensed("sensor.stuck", [3e5, 4e5, 5e5]) == [3e5, 3e5, 3e5]
    assert sensed("sensor.stuck", [3e5, 4e5], value=1e5) == [1e5, 1e5]


def test_offset_gain_short_and_out_of_range_readings():
    assert sensed("sensor.offset", [3e5], offset=-0.2e5) == [2.8e5]
    assert sensed("sensor.gain", [3e5], gain=1.1) == [pytest.approx(3.3e5)]
    assert sensed("sensor.short_to_ground", [3e5]) == [0.0]
    assert sensed("sensor.out_of_range", [3e5], value=20e5) == [20e5]


def test_drift_grows_with_time_since_onset():
    assert sensed("sensor.drift", [3e5, 3e5], times=[0.0, 2.0], rate=1e4) == [3e5, pytest.approx(3.2e5)]


def test_noise_has_the_given_deviation_and_repeats_with_its_seed():
    a = np.array(sensed("sensor.noise", [3e5] * 4000, std=1e3, seed=7))
    b = np.array(sensed("sensor.noise", [3e5] * 4000, std=1e3, seed=7))
    assert np.array_equal(a, b)
    assert a.mean() == pytest.approx(3e5, abs=4 * 1e3 / math.sqrt(4000))
    assert a.std() == pytest.approx(1e3, rel=0.05)


# ---- bus ----


def frames(name, n):
    return [SimpleNamespace(name=name, k=k) for k in range(n)]


def pass_through(fault, ctx, batches):
    out = []
    for t, batch in batches:
        out.append(fault.transmit(ctx, batch, t))
    return out


def test_drop_every_third_frame_of_one_message_only():
    ctx, fault = act("bus.drop", message="EPC_Chamber", every=3)
    batch = frames("EPC_Chamber", 6) + frames("EPC_Supply", 2)
    kept = fault.transmit(ctx, batch, 0.0)
    assert [f.k for f in kept if f.name == "EPC_Chamber"] == [0, 1, 3, 4]
    assert sum(f.name == "EPC_Supply" for f in kept) == 2


def test_drop_all_and_drop_at_random_with_a_rate():
    ctx, fault = act("bus.drop", message="EPC_Chamber")
    assert fault.transmit(ctx, frames("EPC_Chamber", 5), 0.0) == []
    ctx, fault = act("bus.drop", message="EPC_Chamber", rate=0.2, seed=3)
    kept = len(fault.transmit(ctx, frames("EPC_Chamber", 10000), 0.0))
    assert abs(kept - 8000) < 4 * math.sqrt(10000 * 0.2 * 0.8)


def test_delayed_frames_come_out_after_the_delay_and_none_is_lost_on_clear():
    ctx, fault = act("bus.delay", message="EPC_Chamber", delay=0.003)
    out = pass_through(fault, ctx, [(0.000, frames("EPC_Chamber", 1)), (0.001, []), (0.002, []),
                                    (0.003, frames("EPC_Supply", 1)), (0.004, frames("EPC_Chamber", 1))])
    assert [[f.name for f in o] for o in out] == [[], [], [], ["EPC_Supply", "EPC_Chamber"], []]
    fault.stop(ctx)
    assert [f.name for f in ctx.released] == ["EPC_Chamber"]


def test_counter_crc_and_stop_faults_set_the_codecs_transmit_settings():
    ctx = context()
    act("bus.counter", ctx, message="EPC_Chamber", mode="freeze")
    act("bus.corrupt_crc", ctx, message="EPC_Chamber")
    act("bus.stop", ctx, message="EPC_Supply")
    assert ctx.tx == {"EPC_Chamber": {"counter": "freeze", "corrupt_crc": True}, "EPC_Supply": {"enabled": False}}


def test_a_message_the_emulator_does_not_send_is_rejected():
    with pytest.raises(FaultParamError, match="not a message the emulator sends"):
        act("bus.stop", context(messages=frozenset({"EPC_Chamber"})), message="EPC_ValveCmd")


# ---- parameters ----


@pytest.mark.parametrize("kind, params, key, message", [
    ("valve.stuck_open", {}, "valve", "missing parameter"),
    ("valve.stuck_open", {"valve": "xx"}, "valve", "not one of sl, bl, se, be"),
    ("valve.stuck_open", {"valve": "sl", "stroke": 0.001}, "stroke", "unknown parameter"),
    ("valve.shorted_turns", {"valve": "sl", "resistance_factor": 1.5}, "resistance_factor", "outside"),
    ("pneumatic.chamber_leak", {"diameter": -0.001}, "diameter", "outside"),
    ("pneumatic.supply_pressure", {"to": "low"}, "to", "not a number"),
    ("sensor.offset", {"signal": "p_chamber", "offset": 1.0}, "signal", "not one of"),
    ("bus.drop", {"message": "EPC_Chamber", "every": 0}, "every", "outside"),
    ("bus.drop", {"message": "EPC_Chamber", "every": 2.5}, "every", "not an integer"),
    ("bus.drop", {"message": "EPC_Chamber", "rate": 1.5}, "rate", "outside"),
    ("bus.drop", {"message": "EPC_Chamber", "rate": 0.5, "every": 2}, "rate", "not both"),
    ("temperature.supply", {"to": 0.0}, "to", "outside"),
])
def test_a_bad_fault_parameter_is_named(kind, params, key, message):
    with pytest.raises(FaultParamError, match=message) as err:
        FAULTS[kind].make(params)
    assert err.value.key == key
