"""The emulated actuator as one object that a program or a test drives.

``Emulator`` builds the period loop from what the user names (bus, CAN matrix, plant
parameters, solver, scenario, logs), runs it lock-step on the virtual clock in the caller's
thread or on the real-time clock in a thread of its own, and lets any thread look at the plant
and change the run at the next period boundary.
"""

import itertools
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from pathlib import Path

import can
import numpy as np

from epc_hil.codec.database import Matrix, load
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.errors import ConfigError, SimulationError
from epc_hil.j1939.node import node_for
from epc_hil.plant.cases import initial_state
from epc_hil.plant.params import Params, load_params
from epc_hil.plant.state import D_NOMINAL, SIGNAL_NAMES
from epc_hil.runtime.bus import BusLink, NullLink, Report, bus_opener, private_channel
from epc_hil.runtime.clock import RealTimeClock, VirtualClock
from epc_hil.runtime.hook import Component
from epc_hil.runtime.log import FrameLog, PlantTrace, check_log_format
from epc_hil.runtime.loop import FROZEN, PeriodLoop
from epc_hil.runtime.virtual import LockstepBus
from epc_hil.scenarios.engine import FaultRecord, ScenarioRun, fault_event, live_scenario
from epc_hil.scenarios.faults import FaultContext
from epc_hil.scenarios.format import Scenario, load_scenario
from epc_hil.scenarios.offline import ScriptedCommands
from epc_hil.scenarios.report import Outcome
from epc_hil.scenarios.verdicts import Verdict
from epc_hil.solver import make_stepper

log = logging.getLogger("epc_hil.runtime")
DEFAULT_INITIAL = "engaged"
DEFAULT_PERIOD = 1e-3  # s
BOOT_BOUND = 1.0  # s of bus time a closed-loop run allows the actuator's boot and address claim
_CLOCKS = {"realtime": RealTimeClock, "virtual": VirtualClock}


def _log_bus_event(t: float, text: str) -> None:
    log.warning("%.3f s: %s", t, text)


class Emulator:
    """The clutch actuator on a CAN bus: plant, codec, scenario and logs behind one object.

    Lock-step on the virtual clock, with the ECU under test in the same thread::

        import can
        from epc_hil import Emulator

        with Emulator() as emulator:                      # a private in-process virtual channel
            ecu = can.Bus(interface="virtual", channel=emulator.channel)
            emulator.run_for(0.2, each_period=lambda em: my_ecu_step(ecu))
            assert emulator.signals["p_ch"] > 2e5         # Pa, as every value: SI units
            emulator.inject("sensor.short_to_ground", signal="p_ch")
            emulator.run_for(0.1, each_period=lambda em: my_ecu_step(ecu))
            ecu.shutdown()

    In real time, the loop in a thread of its own, against the ECU's own timing::

        with Emulator(scenario="scenarios/pressure-sensor-fails.toml") as emulator:
            emulator.start()
            run_my_ecu(channel=emulator.channel, seconds=1.0)
            assert emulator.outcome().passed              # the scenario's verdicts

    ``bus`` is any python-can bus: a ``can.BusABC`` (shut down with the emulator), a function
    opening one (called again to reconnect after a failure), or the keyword arguments of
    ``can.Bus`` as a dict; ``None`` (the default) opens a private ``virtual`` channel named
    ``channel``, and ``False`` none at all (an offline run: a scenario's ``[[commands]]`` play
    the ECU). ``dbc`` and ``mapping`` are file paths, or ``matrix`` a loaded ``Matrix``;
    ``params`` a ``Params`` or a TOML file of entries overriding Table 7; ``solver`` a name of ``epc_hil.solver.SOLVERS``
    or a ``Stepper`` subclass; ``scenario`` a scenario file or ``Scenario`` (it sets the start
    state; else ``initial`` names it). ``clock`` is ``"virtual"`` or ``"realtime"``; unset, it
    is real time for ``start`` and ``run``, virtual for ``step`` and ``run_for``. ``log`` and
    ``trace`` are file paths (frames as .blf/.asc/.log; the plant as CSV, ``trace_rate`` rows
    per simulated second). ``on_event`` sees every fault applied or cleared, ``report`` every
    bus event (default: the ``epc_hil.runtime`` logger); ``components`` go into the period
    loop (``epc_hil.runtime.hook.Component``).

    Requests (``pause``, ``resume``, ``reset``, ``inject``, ``clear``, ``at_boundary``) may
    come from any thread: they are queued and done at the next period boundary, in the loop's
    thread, and return a ``concurrent.futures.Future``.
    """

    def __init__(
        self,
        bus=None,
        *,
        dbc=None,
        mapping=None,
        matrix: Matrix | None = None,
        params=None,
        solver="realtime",
        scenario=None,
        initial: str | None = None,
        period: float | None = None,
        clock: str | None = None,
        log=None,
        trace=None,
        trace_rate: float = 100.0,
        seed: int | None = None,
        on_event: Callable[[FaultRecord], None] | None = None,
        report: Report = _log_bus_event,
        components: Sequence[Component] = (),
        network: bool = False,
    ):
        if clock not in (None, *_CLOCKS):
            raise ConfigError(f"clock {clock!r}: not one of {', '.join(_CLOCKS)}")
        self.scenario: Scenario | None = (None if scenario is None else
                                          scenario if isinstance(scenario, Scenario) else load_scenario(scenario))
        self.on_event = on_event
        self.matrix = matrix if matrix is not None else load(dbc, mapping)
        params = params if isinstance(params, Params) else load_params(overrides=params)
        stepper = make_stepper(solver, params, initial_state(initial or DEFAULT_INITIAL))
        if period is None:
            period = self.scenario.period if self.scenario is not None else DEFAULT_PERIOD
        if log:
            check_log_format(log)
        self.channel: str | None = None  # the private virtual channel, if that is the bus
        if bus is False:
            commands = self.scenario.commands if self.scenario is not None else ()
            link, codec = NullLink(), ScriptedCommands(commands, PlantCodec(self.matrix).sent_messages)
        else:
            if bus is None:
                self.channel = private_channel()
                opener = lambda: LockstepBus(channel=self.channel)  # noqa: E731
            elif isinstance(bus, can.BusABC):
                opener = lambda: bus  # noqa: E731 (the given bus is the only one there is)
            elif callable(bus):
                opener = bus
            else:
                opener = bus_opener(bus)
            codec = PlantCodec(self.matrix, seed=seed)
            link = BusLink(opener, report)
        self._clock_kind = clock
        self._run = None if self.scenario is None else ScenarioRun(self.scenario, self._event)
        # With ``network``, the actuator (and a closed-loop run's reference ECU) is a J1939 node
        # when the mapping gives it a NAME (docs/can.md), as `epc-hil run` is. Offline there is
        # no bus to claim an address on: it is on the network from the start, for DM1.
        self.network = network
        j1939 = node_for(PlantCodec(self.matrix), answers=True) if network else None
        if j1939 is not None and bus is False:
            j1939.go_online(0.0)
        # Every input is read and the bus opened before the outputs are: a start that fails
        # leaves no earlier log or trace touched, and closes the bus.
        made = []
        try:
            self.loop = PeriodLoop(link, codec, stepper, _CLOCKS[clock or "virtual"](period), scenario=self._run,
                                   components=components, j1939=j1939)
            if log:
                self.loop.frame_log = FrameLog(log)
                made.append(self.loop.frame_log)
            if isinstance(trace, (str, Path)):
                self.loop.trace = PlantTrace(trace, 1.0 / trace_rate)
                made.append(self.loop.trace)
            else:
                self.loop.trace = trace
        except BaseException:
            for sink in made:
                sink.output.discard()
            link.close()
            raise
        self.loop.plant_signals = self.loop.signals = stepper.signals(self.loop.u, self.loop.d)
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None
        self._outcome: Outcome | None = None
        self._error: str | None = None  # why the plant stopped, for the outcome
        self.reference_ecu = None  # the EcuNode of a closed-loop run_scenario
        self._ids = itertools.count()
        self._closed = False

    # -- what it is made of -------------------------------------------------------------------

    @property
    def codec(self):
        return self.loop.codec

    @property
    def stepper(self):
        return self.loop.stepper

    @property
    def link(self):
        return self.loop.link

    @property
    def observers(self) -> list:
        """Called with the loop after each period's timed part (live views); must not block."""
        return self.loop.observers

    @property
    def frame_log(self) -> FrameLog | None:
        return self.loop.frame_log

    @property
    def period(self) -> float:
        return self.loop.period

    @property
    def t(self) -> float:
        """Simulated time, s."""
        return self.loop.stepper.t

    # -- what the plant does ------------------------------------------------------------------

    @property
    def signals(self) -> dict[str, float]:
        """The plant's signals at the last period boundary by name (``SIGNAL_NAMES``: currents,
        ``p_ch``, ``x_pst``, terminal voltages, ...), in SI units, before any sensor fault."""
        return dict(zip(SIGNAL_NAMES, self.loop.plant_signals.tolist()))

    @property
    def sensed(self) -> dict[str, float]:
        """The same signals as the sensors reported them, after the sensor faults."""
        return dict(zip(SIGNAL_NAMES, self.loop.signals.tolist()))

    @property
    def duties(self) -> np.ndarray:
        """The valve duties applied over the current period (``INPUT_NAMES`` order)."""
        return self.loop.u.copy()

    def status(self) -> dict:
        """Run state, simulated time, real-time factor, overruns, active fault bits."""
        return self.loop.status()

    def summary(self) -> dict:
        """The run's figures (cycles, timing, frames in and out, bus events)."""
        return self.loop.summary()

    @property
    def records(self) -> list[FaultRecord]:
        """Every fault applied, cleared or run out so far."""
        return [] if self._run is None else list(self._run.records)

    # -- lock-step on the virtual clock -------------------------------------------------------

    def step(self, advance: bool = True) -> None:
        """One period, in the calling thread."""
        self._lockstep()
        try:
            self.loop.step(advance)
        except SimulationError as exc:
            self.loop.ended_by(exc)
            raise

    def _lockstep(self) -> None:
        """Ready for periods in the calling thread: on the virtual clock unless one was chosen."""
        self._use_clock("virtual")
        if self._thread is not None:
            raise RuntimeError("the emulator runs in its own thread: use requests, not step()")

    def run_for(self, seconds: float, each_period: Callable[["Emulator"], None] | None = None) -> None:
        """``seconds`` of simulated time, period by period; ``each_period(emulator)`` runs
        before each boundary (an ECU in the same thread reads what the last one sent and sends
        its command here)."""
        with FROZEN:
            for _ in range(round(seconds / self.period)):
                if each_period is not None:
                    each_period(self)
                self.step()

    def run_scenario(self, each_period: Callable[["Emulator"], None] | None = None) -> Outcome:
        """The scenario from its start for its duration, lock-step on the virtual clock, and
        its outcome. With an ``[ecu]`` program on the private channel the reference ECU plays
        the ECU, at its command frame's cycle time; offline (``bus=False``) the file's
        ``[[commands]]`` do; else whatever ``each_period`` or the bus brings."""
        scenario = self._require_scenario()
        if self.loop.cycles:
            raise RuntimeError("run_scenario starts a scenario from its beginning: use a fresh emulator")
        node = None
        if scenario.ecu is not None and self.channel is not None:
            node = self.reference_ecu = self._reference_ecu()
        every = 1 if node is None else max(1, round(node.period / self.period))
        n = scenario.periods
        # On a bus, simulated time stands still while the actuator claims its address: the
        # run goes on until the plant has covered the scenario (bounded, for a node that
        # never gets on the network).
        boot = 0 if self.loop.j1939 is None or self.channel is None else round(BOOT_BOUND / self.period)
        # Offline runs end on the last boundary; closed-loop runs complete its period.
        complete_last = node is not None or bool(boot)
        # What ``step`` checks every period holds for the whole run: checked once, and the
        # loop stepped directly.
        self._lockstep()
        step = self.loop.step
        try:
            with FROZEN:  # a full collection of all the process holds would cost as much as the run
                for k in range(n + 1 + boot):
                    if boot and self.t >= scenario.duration + 0.5 * self.period:
                        break
                    if node is not None and k % every == 0:
                        node.tick(self.t)
                    if each_period is not None:
                        each_period(self)
                    step(k < n or complete_last)
        except SimulationError as exc:
            self.loop.ended_by(exc)
            self._error = str(exc)
        return self.outcome()

    def _reference_ecu(self):
        from epc_hil.ecu.characteristic import Characteristic
        from epc_hil.ecu.controller import ClutchEcu, EcuParams
        from epc_hil.ecu.node import EcuNode

        steps, shift = self.scenario.ecu
        bus = LockstepBus(channel=self.channel)
        # Calibrated for the clutch and actuator the plant's files describe, as built: the
        # scenario's parameter changes and faults are the spread and wear it must cope with.
        plant = self.stepper.params
        if Path(plant.origin).is_file():
            plant = load_params(plant.origin, load_curve=plant.load_origin or None)
        clutch = Characteristic.of(plant)
        return EcuNode(bus, ClutchEcu(steps, EcuParams(shift=shift, clutch=clutch)), EcuCodec(self.matrix),
                       network=self.network)

    # -- on the real-time clock ---------------------------------------------------------------

    def run(self, duration: float = math.inf, on_status=None, status_every: float = 0.5) -> dict:
        """Run in the calling thread for ``duration`` s of simulated time or until ``stop``;
        ``on_status(loop)`` every ``status_every`` s of wall time; then close. The summary."""
        self._use_clock("realtime")
        try:
            return self.loop.run(duration, on_status=on_status, status_every=status_every)
        except SimulationError as exc:
            self._error = str(exc)  # the outcome's
            raise

    def start(self, duration: float = math.inf) -> "Emulator":
        """Run in a thread of its own until ``stop`` (or for ``duration`` s)."""
        if self._thread is not None:
            raise RuntimeError("the emulator is already running")
        self._use_clock("realtime")

        def loop():
            try:
                self.loop.run(duration)
            except BaseException as exc:
                self._failure = exc
                if isinstance(exc, SimulationError):
                    self._error = str(exc)
                log.error("the emulator stopped: %s", exc)

        self._thread = threading.Thread(target=loop, name="epc-hil emulator", daemon=True)
        self._thread.start()
        return self

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait_until(self, condition: Callable[["Emulator"], bool], timeout: float | None = None) -> None:
        """Block until ``condition(emulator)`` holds (checked about once a period) while the
        emulator runs in its thread; ``TimeoutError`` after ``timeout`` s of wall time."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not condition(self):
            if not self.running:
                raise RuntimeError("the emulator is not running" if self._failure is None
                                   else f"the emulator stopped: {self._failure}")
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"condition not met within {timeout:g} s")
            time.sleep(self.period)

    def stop(self, reason: str = "stopped") -> None:
        """End the run after the current period (safe from a signal handler of the thread
        running it); wait for the emulator's own thread, and raise what ended it, if anything."""
        self.loop.stop(reason)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
            failure, self._failure = self._failure, None
            if failure is not None:
                raise failure

    # -- requests, done at the next boundary --------------------------------------------------

    def at_boundary(self, action: Callable[["Emulator"], object]) -> Future:
        """``action(emulator)`` at the next period boundary, in the loop's thread."""
        return self.loop.request(lambda: action(self))

    def pause(self) -> Future:
        """Hold the plant at the next boundary; the bus and the status frames go on."""
        return self.loop.request(self.loop.pause)

    def resume(self) -> Future:
        return self.loop.request(self.loop.resume)

    def reset(self) -> Future:
        """A power cycle at the next boundary: the plant back to its start state."""
        return self.loop.request(self.loop.reset)

    def inject(self, fault: str, *, id: str | None = None, duration: float | None = None, **params) -> str:
        """Apply a fault of the library (``epc-hil scenarios list --faults``) at the next
        boundary, for ``duration`` s or until ``clear``; its parameters are checked now, as in
        a scenario file (``ConfigError``). Its id, for ``clear``."""
        p = self.stepper.params.p
        ctx = FaultContext(d=D_NOMINAL.copy(), p=p.copy(), p_base=p, messages=self.codec.sent_messages)
        id = f"{fault}#{next(self._ids)}" if id is None else id
        if self._run is not None and any(a.event.id == id for a in self._run.active):
            raise ConfigError(f"a fault with id {id!r} is already active")
        event = fault_event(fault, params, id, duration, ctx)

        def apply():
            if self._run is None:
                self._run = ScenarioRun(live_scenario(self.loop.d, self.period), self._event)
                self._run.attach(self.stepper, self.codec, self.loop.d)
                self.loop.scenario = self._run
            self._run.apply(event, self.t)
        self.loop.request(apply)
        return id

    def clear(self, id: str) -> Future:
        """Clear the active fault ``id`` at the next boundary; the future says if one was."""
        return self.loop.request(lambda: self._run is not None and self._run.clear(id, self.t))

    # -- the scenario's verdicts --------------------------------------------------------------

    def outcome(self) -> Outcome:
        """The scenario's verdicts, decided now (a running emulator is stopped first), with
        its fault records and the time reached; the same object every later call."""
        scenario = self._require_scenario()
        if self._outcome is None:
            if self._thread is not None:
                try:
                    self.stop("outcome taken")
                except SimulationError:
                    pass  # the outcome's error
            t_end = self.t
            self._outcome = Outcome(scenario, self._run.finish(t_end), self._run.records, t_end, self._error)
        return self._outcome

    @property
    def verdicts(self) -> list[Verdict]:
        return self.outcome().verdicts

    @property
    def ended(self) -> bool:
        """The run is over and its loop closed: a request now would never be served."""
        return self.loop.closed

    def decided(self) -> list[tuple[str, Verdict | None]]:
        """Each expectation of the scenario by name with its verdict once decided, None while
        it is open; from any thread, without stopping the run (``outcome`` decides them all)."""
        if self.scenario is None:
            return []
        return [(m.exp.name, m.verdict) for m in list(self._run.monitors)]

    def _require_scenario(self) -> Scenario:
        if self.scenario is None:
            raise ConfigError("this emulator has no scenario: give Emulator(scenario=FILE)")
        return self.scenario

    def _event(self, record: FaultRecord) -> None:
        if self.loop.frame_log is not None:
            clock = self.loop.clock
            self.loop.frame_log.event(str(record).strip(), clock.epoch + clock.now())
        if self.on_event is not None:
            self.on_event(record)

    def _use_clock(self, kind: str) -> None:
        """The clock ``kind`` unless one was chosen; fixed by the first period."""
        if self._clock_kind is None:
            self._clock_kind = kind
            if self.loop.cycles == 0 and not isinstance(self.loop.clock, _CLOCKS[kind]):
                self.loop.clock = _CLOCKS[kind](self.period)

    # -- the end ------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop, say ``Stopped`` on the bus, close the logs and the bus; once only."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._thread is not None:
                self.stop("closed")
        finally:
            self.loop.close()
            if self.reference_ecu is not None:
                self.reference_ecu.bus.shutdown()

    def __enter__(self) -> "Emulator":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
