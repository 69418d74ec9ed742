"""The timeline engine: fires a scenario's events and lets its active faults act.

``ScenarioRun`` is the ``epc_hil.runtime.hook.ScenarioHook`` of the period loop, live or on
the virtual clock, and of the offline runner alike. Each period, at the boundary t:

1. ``step(t, d)``: fires the events that are due (times reached, conditions that held at
   the last sample, host triggers, durations run out), then rebuilds ``d``, ``Stepper.p`` and
   the codec's transmit settings from the active faults (only where they may change: a fault
   applied or cleared, or one whose model varies with time; else they keep what the last
   rebuild made of them). ``next_step`` says when it next has any of this to do: the loop
   calls it from then on only;
2. ``sense(t, signals, u)``: the sensor faults change a copy of the signals, which it returns
   (the signals themselves while no sensor fault is active); the sample (state, the duties
   ``u`` the loop applies, disturbances, true and sensed signals) goes to the expectations
   that may still change and to the condition triggers;
3. ``transmit(t, frames)``: the bus faults filter the frames to send; ``transmits`` says
   whether there is any (or frames held back to release), else the loop does not call it.

``apply`` and ``clear`` inject and clear faults at run time, as a file's events would.
``finish(t)`` closes the run and gives the verdicts. Every applied and cleared fault is a
``FaultRecord`` in ``records``, goes to ``on_event`` and to the ``epc_hil.scenarios`` logger;
``fault_bits`` is the status frame's active-fault field (bit i: ``GROUPS[i]``), ``active_faults``
what the J1939 node's DTC table reads; the loop sets ``dm1`` to the DTCs of the emulator's last DM1.
"""

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from epc_hil.errors import ConfigError, SignalDomainError
from epc_hil.j1939.dtc import fault_parameters
from epc_hil.plant import params as P
from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.state import M_CH, P_CH, SIGNAL_NAMES, STATE_NAMES, T_AMB, X_PST
from epc_hil.scenarios.faults import FAULTS, GROUPS, Fault, FaultContext, FaultParamError
from epc_hil.scenarios.format import Event, Scenario, Start
from epc_hil.scenarios.variables import Sample
from epc_hil.scenarios.verdicts import Monitor, Verdict

log = logging.getLogger("epc_hil.scenarios")
_EPS = 1e-9  # s


@dataclass(frozen=True)
class FaultRecord:
    """A fault applied, cleared or run out, when and why."""

    t: float
    action: str  # apply, clear, expire
    id: str
    fault: str
    params: dict
    cause: str  # "at 0.3 s", "when x_pst > 0.010", "on host trigger 3", "after 0.2 s" (a duration), "on request"

    def __str__(self):
        params = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{self.t:9.4f} s  {self.action:6} {self.id} ({self.fault}{': ' + params if params else ''}) {self.cause}"


def start_state(start: Start, p: np.ndarray) -> np.ndarray:
    """The named initial state with the file's overrides. When the chamber pressure or the
    piston position is changed but not the gas mass, the mass is set for air at ambient
    temperature in the new volume (eqs. 23, 26), so that a start is not a hidden temperature step."""
    x = np.array(INITIAL_STATES[start.case], dtype=float)
    for name, value in start.states.items():
        x[STATE_NAMES.index(name)] = value
    if {"p_ch", "x_pst"} & start.states.keys() and "m_ch" not in start.states:
        volume = p[P.V_D] + x[X_PST] * p[P.A_PST]
        x[M_CH] = x[P_CH] * volume / (p[P.R_GAS] * start.d[T_AMB])
    return x


def check_faults(scenario: Scenario, ctx: FaultContext) -> None:
    """Check every fault of ``scenario`` against the plant's parameters and the bus's messages."""
    for event in scenario.events:
        if event.kind is not None:
            try:
                event.make_fault().validate(ctx)
            except FaultParamError as exc:
                raise ConfigError(f"{scenario.path}: {event.key}.{exc.key}: {exc}") from None


def fault_event(fault: str, params: dict, id: str, duration: float | None, ctx: FaultContext) -> Event:
    """A fault to apply at run time, checked as a scenario file's event is (its parameters,
    then against the plant and the bus in ``ctx``); errors name the fault and the key."""
    kind = FAULTS.get(fault)
    if kind is None:
        raise ConfigError(f"unknown fault {fault!r} (see epc-hil scenarios list --faults)")
    if duration is not None and not (isinstance(duration, (int, float)) and math.isfinite(duration)
                                     and duration > 0):
        raise ConfigError(f"{fault}: duration: {duration!r} is not a positive number of seconds")
    event = Event(key=fault, id=id, at=None, when=None, trigger=None, kind=kind, params=dict(params),
                  clear=None, duration=duration)
    try:
        event.make_fault().validate(ctx)
    except FaultParamError as exc:
        raise ConfigError(f"{fault}: {exc.key}: {exc}") from None
    return event


def live_scenario(d: np.ndarray, period: float) -> Scenario:
    """The scenario of a run that has none, for faults injected at run time: no events, no
    expectations, no end."""
    return Scenario(path=Path("<run time>"), name="run-time faults", description="faults injected at run time",
                    duration=math.inf, period=period, start=Start("engaged", {}, d.copy()), commands=(),
                    events=(), expectations=(), ecu=None)


@dataclass
class _Active:
    event: Event
    fault: Fault
    t_on: float


class ScenarioRun:
    def __init__(self, scenario: Scenario, on_event=None):
        self.scenario, self.on_event = scenario, on_event
        self.ctx: FaultContext | None = None
        self.stepper = self.codec = None
        # Pending events by kind, each in file order: a period looks at the next timed event
        # only, and at the conditions still waiting; the events due fire in file order.
        self._order = {id(e): n for n, e in enumerate(scenario.events)}
        self._timed = sorted((e for e in scenario.events if e.at is not None), key=lambda e: e.at)
        self._next_timed = 0
        self._next_at = self._timed[0].at - _EPS if self._timed else math.inf  # s: when the next one is due
        self.waiting = [e for e in scenario.events if e.when is not None]
        self.on_trigger = [e for e in scenario.events if e.trigger is not None]
        self.due: list[Event] = []  # condition and host triggers to fire at the next boundary
        self.active: list[_Active] = []
        self.fired: dict[str, float] = {}
        self.records: list[FaultRecord] = []
        self.monitors = [Monitor(e, scenario.duration) for e in scenario.expectations]
        # The monitors a later sample may still change, and of them those whose window holds
        # the present sample: only these are fed. _turn is the next time either changes (a
        # window opens or closes); an anchor event firing brings it forward (_regroup).
        self._watching = list(self.monitors)
        self._feeding: list[Monitor] = []
        self._turn = -math.inf
        # One sample, its fields replaced at each boundary: conditions read it and keep nothing.
        none = np.zeros(0)
        self._sample = Sample(0.0, none, none, none, none, none)
        self.fault_bits = 0
        # The active faults as (kind, parameters with their defaults), for the DTC table.
        self.active_faults: list[tuple[str, dict]] = []
        # The active faults whose sense or transmit acts (the others' are no-ops), in the order applied.
        self._sensing: list[Fault] = []
        self._transmitting: list[Fault] = []
        self._stale = True  # whether d, p and the transmit settings need rebuilding at the next step
        self._varying = False  # whether an active fault's model changes with time (Fault.varies)
        self._next_expiry = math.inf  # s: when the first active fault with a duration runs out
        self.next_step = -math.inf  # s: from when step has something to do (_wake)
        self.transmits = False  # whether transmit has anything to do: bus faults, frames to release
        self.dm1: frozenset = frozenset()  # the DTCs of the emulator's last DM1, set by the loop

    def start(self, stepper, codec, d: np.ndarray) -> None:
        """Reset the plant to the scenario's initial state and disturbances; check every fault
        against the plant's parameters and the codec's messages before the first period.
        ``codec`` offers ``sent_messages``, ``message_of(frame)`` and ``apply_tx(settings)`` as
        ``epc_hil.codec.plant_side.PlantCodec`` does."""
        stepper.reset(start_state(self.scenario.start, stepper.p), 0.0)
        d[:] = self.scenario.start.d
        self.attach(stepper, codec, d)
        check_faults(self.scenario, self.ctx)

    def attach(self, stepper, codec, d: np.ndarray) -> None:
        """Act on ``stepper``, ``codec`` and ``d`` from their present state on (``start``
        without the reset: a run that gets its first fault at run time)."""
        self.stepper, self.codec = stepper, codec
        self.ctx = FaultContext(d=d, p=stepper.p, p_base=stepper.p.copy(), messages=codec.sent_messages,
                                message_of=codec.message_of)

    # -- 1. the period boundary ----------------------------------------------------------

    def step(self, t: float, d: np.ndarray) -> None:
        """The boundary at ``t``: the events due, and ``d``, ``p`` and the transmit settings
        rebuilt where they may have changed."""
        if t >= self._next_expiry:
            for a in [a for a in self.active if a.event.duration is not None and t >= a.t_on + a.event.duration - _EPS]:
                self._stop(a, t, "expire", f"after {a.event.duration:g} s")
        if self.due or t >= self._next_at:
            self._fire_due(t)
        # d, p and the transmit settings hold what the last rebuild made of them until a fault
        # is applied or cleared, or while an active fault's model changes with time (a ramp):
        # only those boundaries, and the first, have to write them again.
        if self._stale or self._varying:
            self._rebuild(t, d)
        self._wake()

    def _wake(self) -> None:
        """``next_step``: at once while an event is due, d and p are stale or a fault varies;
        else the next timed event or the first run-out duration. Called wherever one of
        those changes."""
        if self.due or self._stale or self._varying:
            self.next_step = -math.inf
        else:
            self.next_step = min(self._next_at, self._next_expiry)

    def _fire_due(self, t: float) -> None:
        due, self.due = self.due, []
        timed = self._timed
        while self._next_timed < len(timed) and t >= timed[self._next_timed].at - _EPS:
            due.append(timed[self._next_timed])
            self._next_timed += 1
        self._next_at = timed[self._next_timed].at - _EPS if self._next_timed < len(timed) else math.inf
        if due:
            fired = {id(e) for e in due}
            self.waiting = [e for e in self.waiting if id(e) not in fired]
            self.on_trigger = [e for e in self.on_trigger if id(e) not in fired]
            for event in sorted(due, key=lambda e: self._order[id(e)]):
                self._fire(event, t, f"at {event.at:g} s" if event.at is not None
                           else f"when {event.when.text}" if event.when is not None
                           else f"on host trigger {event.trigger}")

    def _rebuild(self, t: float, d: np.ndarray) -> None:
        """``d``, ``p`` and the transmit settings from their fault-free values, then every active
        fault acting on them in the order applied."""
        ctx = self.ctx
        ctx.d = d
        np.copyto(d, self.scenario.start.d)
        np.copyto(ctx.p, ctx.p_base)
        ctx.tx.clear()
        for a in self.active:
            a.fault.model(ctx, t)
        self.codec.apply_tx(ctx.tx)
        self._stale = False
        self._varying = any(a.fault.varies(t) for a in self.active)

    def trigger(self, t: float, event: int) -> None:
        """The test host asked for event number ``event``: the events with that ``trigger``
        fire at the next ``step`` (the loop asks before the step of the same boundary)."""
        self.due.extend(e for e in self.on_trigger if e.trigger == event and e not in self.due)
        self._wake()

    def apply(self, event: Event, t: float) -> None:
        """Apply the fault of ``event`` (``fault_event``) now, at the boundary ``t``; it acts from
        this boundary on (call it before ``step``)."""
        if any(a.event.id == event.id for a in self.active):
            raise ConfigError(f"a fault with id {event.id!r} is already active")
        self._fire(event, t, "on request")

    def clear(self, id: str, t: float) -> bool:
        """Clear the active fault ``id`` now; False if none is active by that id."""
        found = [a for a in self.active if a.event.id == id]
        for a in found:
            self._stop(a, t, "clear", "on request")
        return bool(found)

    def _fire(self, event: Event, t: float, cause: str) -> None:
        self.fired[event.id] = t
        for m in self._watching:
            if m.exp.after == event.id:  # its window opens from now
                m.anchor(t)
                self._turn = -math.inf
        if event.kind is None:
            for a in [a for a in self.active if a.event.id == event.clear]:
                self._stop(a, t, "clear", cause)
            return
        fault = event.make_fault()
        fault.start(self.ctx, t)
        self.active.append(_Active(event, fault, t))
        self._record(FaultRecord(t, "apply", event.id, event.kind.name, event.params, cause))

    def _stop(self, a: _Active, t: float, action: str, cause: str) -> None:
        self.active.remove(a)
        a.fault.stop(self.ctx)
        self._record(FaultRecord(t, action, a.event.id, a.event.kind.name, a.event.params, cause))

    def _record(self, record: FaultRecord) -> None:
        self.records.append(record)
        self._stale = True
        self.fault_bits = 0
        for a in self.active:
            self.fault_bits |= 1 << GROUPS.index(a.fault.group)
        # Made here, where the active faults change, rather than each period the J1939 node reads it.
        self.active_faults = [(a.event.kind.name, fault_parameters(a.event.kind.name, a.event.params))
                              for a in self.active]
        self._next_expiry = min((a.t_on + a.event.duration - _EPS for a in self.active if a.event.duration is not None),
                                default=math.inf)
        self._sensing = [a.fault for a in self.active if type(a.fault).sense is not Fault.sense]
        self._transmitting = [a.fault for a in self.active if type(a.fault).transmit is not Fault.transmit]
        self.transmits = bool(self._transmitting or self.ctx.released)
        self._wake()
        log.info("%s", record)
        if self.on_event is not None:
            self.on_event(record)

    # -- 2. the signals at the boundary --------------------------------------------------

    def sense(self, t: float, signals: np.ndarray, u: np.ndarray) -> np.ndarray:
        if self._sensing:
            sensed = signals.copy()
            for fault in self._sensing:
                fault.sense(sensed, t)
            # Faults that overflow or meet an inf are diagnosed here. An inf or a NaN makes the
            # sum of all no number either (a sum of finite values may overflow: numpy's test
            # tells those apart), and the sum in Python floats costs half of numpy's test.
            if not math.isfinite(sum(sensed.tolist())) and not np.isfinite(sensed).all():
                self._not_a_number(sensed, t)
        else:
            sensed = signals  # as the plant gives them: nothing writes either array after this
        if t >= self._turn:
            self._regroup(t)
        if self.waiting or self._feeding:
            sample = self._sample
            sample.t, sample.x, sample.u, sample.d = t, self.stepper.x, u, self.ctx.d
            sample.signals, sample.sensed, sample.dm1 = signals, sensed, self.dm1
            for event in self.waiting:
                if event not in self.due and event.when.holds(sample):
                    self.due.append(event)
                    self.next_step = -math.inf
            listening = True
            for m in self._feeding:
                listening = m.watch(sample) and listening
            if not listening:
                self._watching = [m for m in self._watching if m.listening]
                self._feeding = [m for m in self._feeding if m.listening]
        return sensed

    def _regroup(self, t: float) -> None:
        """The monitors whose window holds ``t``, and the next time that may change: the
        first window to open, or the first to close, of the monitors still watching. A window
        that has closed stays closed until its anchor fires again (``_fire``)."""
        feeding, turn = [], math.inf
        for m in self._watching:
            if t < m.t_first:
                turn = min(turn, m.t_first)
            elif t <= m.t_last:
                feeding.append(m)
                turn = min(turn, m.t_last)
        self._feeding, self._turn = feeding, turn

    def _not_a_number(self, sensed: np.ndarray, t: float) -> None:
        """Sensor faults that compose to inf or NaN (a gain of 1e308, then 0) end the run as a
        plant that left its domain does, naming the signal and the faults on it."""
        j = int(np.flatnonzero(~np.isfinite(sensed))[0])
        name = SIGNAL_NAMES[j]
        on_it = [a.event.id for a in self.active if getattr(a.fault, "i", None) == j]
        raise SignalDomainError(name, float(sensed[j]), t, f"the sensor faults {', '.join(on_it)} give no number")

    # -- 3. the frames due at the boundary -----------------------------------------------

    def transmit(self, t: float, frames: list) -> list:
        if self.ctx.released:
            frames = self.ctx.released + list(frames)
            self.ctx.released = []
        for fault in self._transmitting:
            frames = fault.transmit(self.ctx, frames, t)
        self.transmits = bool(self._transmitting)
        return frames

    def finish(self, t: float) -> list[Verdict]:
        return [m.finish(t, self.fired.get(m.exp.after)) for m in self.monitors]
