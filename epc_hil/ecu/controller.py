"""The reference clutch ECU's logic, free of any bus: sensor values in, duty cycles out.

``ClutchEcu`` runs the program's steps one after the other (a held set-point, a gear shift),
feeds the position tracker and guards it with the fault watch. The bus node
(``epc_hil.ecu.node``) calls it; tests call it directly against the plant.
"""

from dataclasses import dataclass, field

import numpy as np

from epc_hil.ecu.characteristic import Characteristic
from epc_hil.ecu.control import ControlParams, PositionController, SE, BE
from epc_hil.ecu.program import Step
from epc_hil.ecu.shift import GearShift, ShiftParams
from epc_hil.ecu.watch import FaultWatch, LatchedFault, WatchParams
from epc_hil.plant.params import load_params
from epc_hil.plant.state import D_NOMINAL, U_SUP

VENT = np.zeros(4, dtype=bool)
VENT[[SE, BE]] = True
U_SUP_NOMINAL = float(D_NOMINAL[U_SUP])  # V: the supply assumed before its frame comes


@dataclass(frozen=True)
class Notice:
    """Something worth telling: a phase change, a reached set-point, a fault."""

    t: float
    text: str


@dataclass(frozen=True)
class EcuParams:
    control: ControlParams = field(default_factory=ControlParams)
    shift: ShiftParams = field(default_factory=ShiftParams)
    watch: WatchParams = field(default_factory=WatchParams)
    # The clutch it is calibrated for (default: the default actuator and clutch, model/).
    clutch: Characteristic = field(default_factory=lambda: Characteristic.of(load_params()))


class ClutchEcu:
    """Runs ``program`` from ``t0``; call ``sensors``/``protection_error`` as frames arrive and
    ``step`` once per command period."""

    def __init__(self, program: list[Step], params: EcuParams | None = None, t0: float = 0.0):
        self.params = params = params or EcuParams()
        self.program = list(program)
        self.tracker = PositionController(params.control, params.clutch)
        self.watch = FaultWatch(params.watch, t0)
        self.notices: list[Notice] = []
        self.shifts: list[GearShift] = []  # every cycle started, with its phase times
        self.phase = "idle"
        self.x_set: float | None = None
        self._next = 0  # index of the program's next step
        self._shift: GearShift | None = None
        self.seen: dict[str, float] = {}  # newest valid value of each sensed signal
        self.dtcs: list = []  # the DTCs of the actuator's last DM1

    @property
    def fault(self) -> LatchedFault | None:
        return self.watch.fault

    @property
    def finished(self) -> bool:
        """Nothing more will happen: every step has started and no shift is still running, or
        a fault has stopped the ECU."""
        return self.fault is not None or (self._next == len(self.program) and self._shift is None)

    def sensors(self, t: float, values: dict[str, float], message: str = "") -> None:
        """A valid sensor frame ``message`` with its values (SI, plant signal names), neither kept
        nor changed (the node hands the same dict again for a frame that repeats the values)."""
        self.seen.update(values)
        self.watch.sensors(t, values, message)
        if "x_pst" in values:
            self.tracker.observe(t, values["x_pst"])
        if "p_ch" in values:
            self.tracker.observe_pressure(t, values["p_ch"])

    def protection_error(self, t: float, message: str, why: str) -> None:
        self.watch.protection_error(t, message, why)

    def diagnostics(self, t: float, lamps: int, dtcs) -> None:
        """The actuator's DM1 changed: its lamp byte and its (DTC, occurrence count) pairs."""
        self.dtcs = [dtc for dtc, _ in dtcs]
        said = ", ".join(f"{dtc} (x{count})" for dtc, count in dtcs) or "no DTC"
        self._say(t, f"actuator DM1: {said}")
        self.watch.diagnostics(t, lamps, self.dtcs)

    def step(self, t: float) -> np.ndarray:
        """The duty cycles (VALVES order) to command at ``t``."""
        self.watch.tick(t)
        fault = self.watch.fault
        if fault is not None:
            if self.phase != "fault":
                self._say(t, f"FAULT {fault}: all valves de-energised")
                self.phase = "fault"
            return self.tracker.release()
        if "x_pst" not in self.seen or "p_ch" not in self.seen:
            return self.tracker.release()  # nothing to act on before the first frames
        self._advance_program(t)
        x_pst, p_ch = self.seen["x_pst"], self.seen["p_ch"]
        if self._shift is not None:
            x_set = self._shift.target(t, x_pst, p_ch)
            self._follow_shift(t)
            if x_set is None:
                return self.tracker.duties(t, VENT, self._U_sup())
            self.x_set = x_set
        if self.x_set is None:
            return self.tracker.release()
        return self.tracker.command(t, self.x_set, x_pst, p_ch, self._U_sup())

    def _U_sup(self) -> float:
        return self.seen.get("U_sup", U_SUP_NOMINAL)

    def _advance_program(self, t: float) -> None:
        if self._shift is not None or self._next == len(self.program):
            return
        step = self.program[self._next]
        if t < step.at:
            return
        self._next += 1
        if step.is_shift:
            self._shift = GearShift(self.params.shift, t)
            self.shifts.append(self._shift)
            self.phase = self._shift.phase
            self._say(t, f"gear shift {len(self.shifts)}: {self.phase}")
        else:
            self.x_set = step.x_set
            self.phase = "track"
            self._say(t, f"set-point {step.x_set * 1e3:.2f} mm")

    def _follow_shift(self, t: float) -> None:
        shift = self._shift
        if shift.phase != self.phase:
            self.phase = shift.phase
            self._say(t, f"gear shift {len(self.shifts)}: {self.phase}")
        if shift.done:
            self._shift, self.x_set, self.phase = None, None, "engaged"
            total = shift.done_at - shift.started["disengage"]
            self._say(t, f"gear shift {len(self.shifts)}: engaged, cycle took {total:.3f} s")

    def _say(self, t: float, text: str) -> None:
        x, p = self.seen.get("x_pst", float("nan")), self.seen.get("p_ch", float("nan"))
        self.notices.append(Notice(t, f"{text}  (x_pst {x * 1e3:.2f} mm, p_ch {p / 1e5:.2f} bar)"))
