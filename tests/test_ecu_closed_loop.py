"""The reference ECU closing the loop with the emulator over an in-process virtual bus, on the
virtual clock: the set-points it reaches, how it uses its valves, the gear-shift cycle, and what
it does under the fault scenarios. Times are simulated time. The set-point and shift runs are
made on both clutches of model/: the springs' degressive curve (the default) and the linear
table, each with the ECU calibrated for it."""

from pathlib import Path

import numpy as np
import pytest

from epc_hil import Emulator
from epc_hil.ecu.control import BE, BL, SE, SL
from epc_hil.ecu.shift import PHASES, ShiftParams
from epc_hil.plant.params import CLUTCH_SPRINGS, LINEAR_TABLE, load_params
from epc_hil.plant.state import P_CH, X_PST
from epc_hil.runtime.summary import format_summary
from epc_hil.scenarios.format import load_scenario, parse_scenario
from epc_hil.scenarios.runner import EXAMPLES

# The tests here share closed-loop runs: with pytest-xdist (scripts/test) they run on one worker, which
# computes them once.
pytestmark = pytest.mark.xdist_group("ecu_closed_loop")

MM = 1e-3
TOLERANCE = 0.6 * MM  # a held set-point: the tracker's start band (0.5 mm) and the sensor's step


class Run:
    """A closed-loop run, sampled every period: plant time, position, pressure, applied duties."""

    def __init__(self, scenario, load_curve=None):
        self.rows = []
        with Emulator(scenario=scenario, params=load_params(load_curve=load_curve)) as emulator:
            self.outcome = emulator.run_scenario(each_period=self._sample)
            self._sample(emulator)  # the state the last period ended in
            self.ecu = emulator.reference_ecu.ecu
            self.summary = emulator.summary()
        t, x, p, *u = np.array(self.rows).T
        self.t, self.x_pst, self.p_ch, self.u = t, x, p, np.array(u).T

    def _sample(self, emulator):
        """Before each boundary: the state the period before it ended in, and its duties."""
        if emulator.loop.cycles:
            s = emulator.stepper
            self.rows.append((s.t, s.x[X_PST], s.x[P_CH], *emulator.duties))

    def between(self, a: float, b: float) -> np.ndarray:
        return (self.t >= a) & (self.t < b)


def closed_loop(duration: float, ecu: dict, load_curve=None) -> Run:
    scenario = {"name": "closed loop", "description": "the reference ECU alone", "duration": duration,
                "ecu": ecu}
    return Run(parse_scenario(scenario, Path("closed-loop test")), load_curve)


@pytest.fixture(scope="module", params=[CLUTCH_SPRINGS, LINEAR_TABLE], ids=["springs", "linear"])
def load_curve(request):
    return request.param


@pytest.fixture(scope="module")
def set_point_run(load_curve):
    # 8 mm and beyond are on the springs' falling branch (maximum at 5.2 mm), 4 mm on the rise.
    # 14.2 -> 15 mm is a fine step out, so the reversal after it starts at the friction band's top.
    steps = [(0.05, 12.0), (0.8, 4.0), (1.6, 8.0), (2.4, 14.2), (2.9, 15.0), (3.4, 14.0), (4.0, 13.2)]
    run = closed_loop(4.6, {"step": [{"at": at, "setpoint_mm": mm} for at, mm in steps]}, load_curve)
    return run, steps + [(4.6, None)]


@pytest.mark.parametrize("k, reach_within", [(0, 0.3), (1, 0.6), (2, 0.4), (3, 0.4), (4, 0.3), (5, 0.3), (6, 0.3)])
def test_set_point_is_reached_in_time_and_held_with_all_valves_closed(set_point_run, k, reach_within):
    run, steps = set_point_run
    (at, mm), (next_at, _) = steps[k], steps[k + 1]
    error = np.abs(run.x_pst - mm * MM)
    window = run.between(at, next_at)
    reached = run.t[window & (error <= TOLERANCE)]
    assert reached.size and reached[0] - at <= reach_within, f"{mm} mm not reached within {reach_within} s"
    settled = run.between(reached[0] + 0.1, next_at)
    assert error[settled].max() <= TOLERANCE
    assert not run.u[run.between(next_at - 0.1, next_at)].any()  # held by friction, not by valves


def test_load_and_exhaust_valves_are_never_open_together(set_point_run):
    run, _ = set_point_run
    loading = run.u[:, [SL, BL]].any(axis=1)
    exhausting = run.u[:, [SE, BE]].any(axis=1)
    assert loading.any() and exhausting.any()
    assert not (loading & exhausting).any()  # IC1


def test_big_valves_move_far_the_small_ones_alone_make_a_fine_step_on_in_one_direction(set_point_run):
    run, _ = set_point_run
    far_out, far_in = run.between(0.05, 0.8), run.between(0.8, 1.6)  # 0 -> 12 mm, 12 -> 4 mm
    assert run.u[far_out, BL].any() and run.u[far_in, BE].any()
    fine_in = run.between(4.0, 4.6)  # 14 -> 13.2 mm, after moving in already
    assert run.u[fine_in, SE].any()
    assert not run.u[fine_in][:, [BL, BE]].any()


def test_a_fine_reversal_crosses_the_friction_band_with_the_big_valve_and_moves_with_the_small(set_point_run):
    run, _ = set_point_run
    reversal = run.between(3.4, 4.0)  # 15 -> 14 mm right after moving out: the friction band
    x_start = run.x_pst[reversal][0]
    first_move = run.t[reversal & (np.abs(run.x_pst - x_start) > 0.05 * MM)][0]
    big = run.t[reversal & (run.u[:, BE] > 0)]
    # The characteristic tells the ECU how far the pressure has to go before the piston lets go:
    # the big valve takes it most of the way at once, and has closed before the piston moves.
    assert big.size and big[0] <= 3.41 and big[-1] < first_move - 0.02
    assert run.u[reversal & (run.t >= first_move), SE].any()


@pytest.fixture(scope="module")
def shift_run(load_curve):
    return closed_loop(3.5, {"step": [{"at": 0.1, "shift": True}]}, load_curve)


def test_gear_shift_runs_every_phase_in_order_and_completes_within_2_5_s(shift_run):
    (shift,) = shift_run.ecu.shifts
    assert shift.done and list(shift.started) == list(PHASES)
    assert shift.done_at - shift.started["disengage"] <= 2.5
    assert shift.started["hold"] - shift.started["disengage"] <= 0.4  # disengaging is the fast part
    assert shift.started["engage-slow"] - shift.started["engage-fast"] <= 0.8
    assert shift.started["vent"] - shift.started["engage-slow"] >= ShiftParams().t_slow


def test_gear_shift_opens_the_clutch_fully_without_overshoot_and_ends_closed_and_vented(shift_run):
    p = ShiftParams()
    (shift,) = shift_run.ecu.shifts
    held = shift_run.between(shift.started["hold"] + 0.05, shift.started["engage-fast"])
    assert np.abs(shift_run.x_pst[held] - p.x_open).max() <= TOLERANCE
    assert shift_run.x_pst.max() <= p.x_open + 1 * MM
    end = shift_run.between(shift.done_at + 0.05, np.inf)
    assert shift_run.x_pst[end].max() <= 0.3 * MM and shift_run.p_ch[end].max() <= p.p_vented
    assert not shift_run.u[end].any() and shift_run.ecu.phase == "engaged"


def test_the_summary_names_the_signal_clamped_on_the_way_out(shift_run):
    # The piston rests pressed into its engaged stop (a spring of c_pst, Table 7) by the clutch's
    # load, some micrometres below X_PST's 0: sent as 0, counted, and named.
    clamped = shift_run.summary["clamped_out_by"]
    assert set(clamped) == {"x_pst"} and clamped["x_pst"] == shift_run.summary["clamped_out"] > 0
    assert -20e-6 < shift_run.x_pst.min() < -0.5e-6
    assert f"values clamped on the way out {clamped['x_pst']} (x_pst {clamped['x_pst']})" in format_summary(
        shift_run.summary)


def test_gear_shift_slow_engage_switches_the_big_exhaust_valve_on_a_few_times_only(shift_run):
    p = ShiftParams()
    (shift,) = shift_run.ecu.shifts
    slow = shift_run.between(shift.started["engage-slow"], shift.started["vent"])
    big, small = (shift_run.u[slow, k] > 0 for k in (BE, SE))
    assert np.count_nonzero(big[1:] & ~big[:-1]) + big[0] <= 4  # a single threshold: 8
    assert np.count_nonzero(small[1:] & ~small[:-1]) <= 1  # no stop-and-go along the ramp
    ramp = p.x_kiss * (1 - np.clip((shift_run.t[slow] - shift.started["engage-slow"]) / p.t_slow, 0, 1))
    assert np.abs(shift_run.x_pst[slow] - ramp).max() <= 1.5 * MM  # still on the ramp, lagging it


@pytest.mark.parametrize("name, fault", [
    ("pressure-sensor-fails", "implausible-pressure"),
    ("chamber-frames-lost", "sensor-timeout"),
    ("chamber-crc-corrupt", "protection"),
    ("chamber-counter-frozen", "protection"),
    ("position-sensor-drift", "implausible-position"),
    ("bus-disturbed-tolerated", None),
])
def test_fault_scenario_passes_with_the_expected_ecu_verdict(name, fault):
    run = Run(load_scenario(EXAMPLES / f"{name}.toml"))
    failed = [v for v in run.outcome.verdicts if not v.passed]
    assert run.outcome.error is None and not failed, failed
    assert (run.ecu.fault.kind if run.ecu.fault else None) == fault
    if fault is not None:
        after = run.t >= run.ecu.fault.t + 0.006  # the command frame after the fault arrived
        assert not run.u[after].any()
