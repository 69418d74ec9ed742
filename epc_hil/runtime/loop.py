"""The period loop: one period of the HIL loop, repeated on a clock.

Each period, at its boundary t_k: drain the bus → requests queued from other threads →
newest valid command → scenario → signals of the state at t_k → sensor faults → frames due
at t_k → bus faults → bus, then advance the plant to t_k+1. A command received during period k is drained at t_k+1 and drives the plant
over period k+1, so the frames due at t_k+2, the end of period k+1, show its effect (the
terminal voltages, which follow the duty at once, already at t_k+1). See docs/runtime.md.
"""

import gc
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future

import numpy as np

from epc_hil.errors import EpcHilError, SimulationError
from epc_hil.j1939.node import J1939Node
from epc_hil.plant.state import D_NOMINAL, N_INPUTS
from epc_hil.runtime.bus import BusLink
from epc_hil.runtime.clock import RealTimeClock, VirtualClock
from epc_hil.runtime.hook import Component, ScenarioHook
from epc_hil.runtime.log import FrameLog, PlantTrace
from epc_hil.runtime.summary import Histogram
from epc_hil.solver.base import Stepper

# Run states by the names of the status frame's value table.
RUNNING, PAUSED, STOPPED, FAULT = "Running", "Paused", "Stopped", "Fault"
_perf = time.perf_counter
RTF_WINDOW = 0.1  # s of the loop's clock over which the status frame's real-time factor is taken
DRAIN_SHARE = 0.5  # of the period, at most, spent reading frames on the real-time clock


class PeriodLoop:
    """The plant behind its codec on a bus, one ``step`` per period of ``clock``.

    ``components`` are further parts of the loop (``hook.Component``: a network management
    node, say), called at every boundary in their order. ``request`` is the one way another
    thread changes a running loop: what it asks is done at the next boundary, in the loop's
    thread. ``epc_hil.Emulator`` builds a loop from names and files.
    """


    def __init__(
        self,
        link: BusLink,
        codec,
        stepper: Stepper,
        clock: RealTimeClock | VirtualClock,
        d: np.ndarray | None = None,
        scenario: ScenarioHook | None = None,
        frame_log: FrameLog | None = None,
        trace: PlantTrace | None = None,
        components: Sequence[Component] = (),
        j1939: J1939Node | None = None,
    ):
        self.link, self.codec, self.stepper, self.clock = link, codec, stepper, clock
        self.j1939 = j1939
        self._address = j1939.config.address if j1939 is not None else None
        # whether the application's frames went out last period (a node online from the start,
        # as offline, lets them out at once)
        self._sending = j1939 is None or j1939.may_transmit(clock.deadline)
        self.period = clock.period
        self.d = (D_NOMINAL if d is None else d).astype(float).copy()
        self.scenario, self.frame_log, self.trace = scenario, frame_log, trace
        self.components = list(components)
        self._requests: deque[tuple[Callable[[], object], Future]] = deque()
        if scenario is not None:
            scenario.start(stepper, codec, self.d)
        self._x0, self._t0 = stepper.x.copy(), stepper.t
        self._t_reset = stepper.t
        self.paused = False
        self.timed_out = True  # no command yet
        self.cycles = 0
        self.frames_out: Counter[str] = Counter()
        self.lateness, self.execution = Histogram(), Histogram()
        self.u = np.zeros(N_INPUTS)
        self.plant_signals: np.ndarray | None = None  # the plant's at the last boundary
        self.signals: np.ndarray | None = None  # as the sensors reported them (sensor faults)
        self.last_timing = (0.0, 0.0)  # the last period's lateness and execution time, s
        # Called with the emulator after each period's timed part (live views, streams): their
        # time is outside the execution figure, and they must not block.
        self.observers: list[Callable[["PeriodLoop"], None]] = []
        self._stop_reason: str | None = None
        self._final_state = STOPPED  # FAULT when the plant left its physical domain
        self._closed = False
        self._wall0 = time.perf_counter()
        self._rtf, self._rtf_mark = 1.0, (0.0, self._t0)

    # -- one period ---------------------------------------------------------------------------

    def step(self, advance: bool = True) -> None:
        """One period; ``advance=False`` ends a run at this boundary: everything but the plant's
        advance to the next one."""
        clock, j1939, components = self.clock, self.j1939, self.components
        lateness = clock.wait()
        started = _perf()
        # The bus lives on the clock's boundaries, which go on while the plant is paused; the
        # plant and the scenario live on simulated time.
        t_bus, t = clock.deadline, self.stepper.t
        # Each frame is timed from its arrival, so that a backlog cannot keep an old command
        # alive past the command timeout. On the real-time clock reading stops after half a
        # period: a flood then waits in the receive queue instead of stretching the period,
        # and with it the time to the fail-safe.
        until = started + DRAIN_SHARE * self.period if clock.realtime else None
        for msg, t_rx in self.link.drain(t_bus, clock.arrival(), until):
            if j1939 is None or not j1939.receive(msg, t_bus):
                for component in components:
                    if component.receive(msg, t_bus):
                        break
                else:
                    self.codec.receive(msg, t_rx)
            if self.frame_log is not None:
                self._log(msg, is_rx=True)
        if self._requests:
            self._serve_requests()
        for component in components:
            component.boundary(self, t)
        if requests := self.codec.pop_requests():  # as good as never
            self._obey(t, requests)
        # What a request or a component may have replaced is read after them.
        scenario, d = self.scenario, self.d
        u, self.timed_out = self.codec.command(t_bus)
        self.u = u
        # While the J1939 node boots and claims its address, the plant and the scenario wait:
        # simulated time starts when the actuator is on the network (docs/runtime.md).
        booting = j1939 is not None and j1939.booting(t_bus)
        live = scenario is not None and not booting
        if live and t >= scenario.next_step:
            scenario.step(t, d)
        signals = self.plant_signals = self.stepper.signals(u, d)
        if live:
            signals = scenario.sense(t, signals, u)
        self.signals = signals
        if (now := clock.now()) - self._rtf_mark[0] >= RTF_WINDOW:
            self._measure_rtf(now)
        sending = j1939 is None or j1939.may_transmit(t_bus)
        if sending and not self._sending:
            self.codec.start(t_bus)
        self._sending = sending
        frames = self.codec.frames_due(t_bus, signals, self.status) if sending else []  # status: when one is due
        if j1939 is not None and j1939.answers and (asked := j1939.pop_asked()):
            frames += self.codec.frames_asked(asked, t_bus, signals, self.status, frames)
        for component in components:
            frames += component.frames_due(t_bus)
        if scenario is not None and scenario.transmits:
            frames = scenario.transmit(t, frames)
        if j1939 is not None:
            frames = self._network(t_bus) + frames
        if frames:
            self._send(t_bus, frames)
        if self.trace is not None:
            self.trace.sample(t, self.stepper.x, u, d)
        if advance and not self.paused and not booting:
            self.stepper.advance(u, d, self.period)
        execution = _perf() - started
        self.execution.add(execution)
        self.lateness.add(lateness)
        clock.done()
        self.cycles += 1
        self.last_timing = (lateness, execution)
        for observe in self.observers:
            observe(self)

    # -- what may change at a boundary --------------------------------------------------------

    def request(self, action: Callable[[], object]) -> Future:
        """Do ``action()`` at the next boundary, in the loop's thread (safe from any thread);
        the future holds its result or its exception."""
        future: Future = Future()
        self._requests.append((action, future))
        return future

    def _serve_requests(self) -> None:
        while self._requests:
            action, future = self._requests.popleft()
            try:
                future.set_result(action())
            except Exception as exc:  # the asking thread sees it; the loop goes on
                future.set_exception(exc)

    def pause(self) -> None:
        """Hold the plant; the bus and the status frames go on."""
        self.paused = True

    def resume(self) -> None:
        self.paused = False

    def reset(self) -> None:
        """A power cycle: the plant back to its start, the codec's counters and timeout anew."""
        t = self.stepper.t
        self.stepper.reset(self._x0, t)
        self.codec.reset()
        self._t_reset = t
        if self.j1939 is not None:
            self.j1939.power_cycle(self.clock.deadline)

    def _obey(self, t: float, requests) -> None:
        """The test host's control frames: run, pause, reset (a power cycle), scenario event."""
        for req in requests:
            if req.request == "Run":
                self.resume()
            elif req.request == "Pause":
                self.pause()
            elif req.request == "Reset":
                self.reset()
            elif req.request == "TriggerEvent" and self.scenario is not None:
                self.scenario.trigger(t, req.event_id)

    def _network(self, t_bus: float) -> list:
        """The J1939 node's frames due, and the codec's frames moved to wherever its address went."""
        faults = self.scenario.active_faults if self.scenario is not None else ()
        frames = self.j1939.frames_due(t_bus, faults)
        if self.scenario is not None:
            self.scenario.dm1 = self.j1939.dm1_sent
        if self.j1939.address is not None and self.j1939.address != self._address:
            self._address = self.j1939.address
            self.codec.readdress(self._address)
        return frames

    def _send(self, t_bus: float, frames) -> None:
        for msg in frames:
            if self.link.send(t_bus, msg):
                if self.frame_log is not None:
                    self._log(msg, is_rx=False)
                name = self.codec.message_of(msg) or (self.j1939 and self.j1939.message_of(msg))
                self.frames_out[name or f"0x{msg.arbitration_id:X}"] += 1

    def _log(self, msg, is_rx: bool) -> None:
        self.frame_log.write(msg, self.clock.epoch + self.clock.now(), is_rx)

    # -- a run --------------------------------------------------------------------------------

    def run(
        self,
        duration: float = float("inf"),
        on_status: Callable[["PeriodLoop"], None] | None = None,
        status_every: float = 0.5,
    ) -> dict:
        """Run ``duration`` s of simulated time or until ``stop``; close the logs; the summary."""
        end = self.stepper.t + duration - 0.5 * self.period
        next_status = status_every
        self._warm_up()
        with FROZEN:
            self.clock.start()
            self._wall0 = time.perf_counter()
            self._rtf_mark = (0.0, self.stepper.t)
            try:
                while self._stop_reason is None and self.stepper.t < end:
                    self.step()
                    if on_status is not None and time.perf_counter() - self._wall0 >= next_status:
                        on_status(self)
                        next_status += status_every
            except BaseException as exc:
                self.ended_by(exc)
                try:
                    self.close()
                except EpcHilError as late:  # a log that failed too: said after the first error
                    exc.add_note(str(late))
                raise
            self.close()
            return self.summary()

    def _warm_up(self) -> None:
        """The first calls into compiled code load it, for milliseconds: make them before the
        clock starts, so that they are not the first period's overrun."""
        x, t = self.stepper.x.copy(), self.stepper.t
        self.stepper.signals(self.u, self.d)
        self.stepper.advance(self.u, self.d, self.period)
        self.stepper.reset(x, t)

    def ended_by(self, exc: BaseException) -> None:
        """What stopped the run, for the summary and the last status frame."""
        self._stop_reason = self._stop_reason or f"{type(exc).__name__}: {exc}"
        if isinstance(exc, SimulationError):
            self._final_state = FAULT

    def stop(self, reason: str) -> None:
        """End the run after the current period (safe to call from a signal handler)."""
        self._stop_reason = reason

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Say ``Stopped`` on the bus, then close the logs and the bus; once only. The bus is
        closed even when a log cannot be (a full disk): that error is raised after."""
        if self._closed:
            return
        self._closed = True
        failures = []
        try:
            self._say_stopped()
        finally:
            for sink in (self.frame_log, self.trace):
                if sink is not None:
                    try:
                        sink.close()
                    except EpcHilError as exc:
                        failures.append(exc)
            for component in self.components:
                component.close(self)
            self.link.close()
        if failures:
            raise failures[0]

    def _say_stopped(self) -> None:
        """The status frames once more, off their schedule, so that the ECU hears the emulator
        stop rather than guessing it from a silence. A bus that is down drops and counts them
        like any other frame."""
        # The scenario's bus faults end with the run: the last word must reach the ECU intact.
        self.codec.apply_tx({})
        t_bus = self.clock.now()
        if self.j1939 is not None and not self.j1939.may_transmit(t_bus):
            return  # not on the network (booting, or its address lost): nothing may go out
        self._send(t_bus, self.codec.status_frames(t_bus, {**self.status(), "run_state": self._final_state}))

    # -- what it reports ----------------------------------------------------------------------

    def _measure_rtf(self, now: float) -> None:
        """Simulated seconds per second of the loop's clock since the mark, ``now`` on it,
        taken once ``RTF_WINDOW`` has passed (1 on the virtual clock, below 1 when overruns
        dropped periods or while paused)."""
        mark_clock, mark_t = self._rtf_mark
        self._rtf = (self.stepper.t - mark_t) / (now - mark_clock)
        self._rtf_mark = (now, self.stepper.t)

    def status(self) -> dict:
        """The status frame's fields that the loop knows (names of the mapping's [status]
        table); the codec adds the command timeout and protection counts."""
        return {
            "sim_time": self.stepper.t - self._t_reset,
            "run_state": PAUSED if self.paused else RUNNING,
            "rt_factor": self._rtf,
            "overruns": self.clock.overruns,
            "rx_lost": self.link.lost,
            "active_faults": 0 if self.scenario is None else self.scenario.fault_bits,
        }

    def summary(self) -> dict:
        """The run's figures, as ``summary.format_summary`` prints them."""
        wall = time.perf_counter() - self._wall0
        simulated = self.stepper.t - self._t0
        return {
            "cycles": self.cycles,
            "t": simulated,
            "wall": wall,
            "rtf": simulated / wall if wall > 0 else float("nan"),
            "overruns": self.clock.overruns,
            "lateness": self.lateness.figures(),
            "execution": self.execution.figures(),
            "frames_in": dict(self.codec.counts),
            "frames_out": dict(self.frames_out),
            "protection_errors": self.codec.protection_errors,
            "command_timeouts": self.codec.timeouts,
            "clamped_out": self.codec.transmitter.clamped,
            "clamped_out_by": dict(self.codec.transmitter.clamped_by),
            "bus": {k: v for k, v in self.link.counts.items() if v},
            **({} if self.j1939 is None else {"j1939": {**self.j1939.counts, "address": self.j1939.address,
                                                        "transport": dict(self.j1939.transport.counts)}}),
            "stopped_by": self._stop_reason,
        }


class _FrozenHeap:
    """While a run goes on, what lived before it is out of the garbage collector's view
    (``gc.freeze``), and back in it after (``gc.unfreeze``).

    A full collection walks every tracked object of the process while holding the interpreter,
    and the start-up leaves some 200,000 of them (modules, the matrix, numba's dispatchers): one
    full collection during a real-time run stopped the loop, and any thread beside it, for about
    100 ms; in a lock-step run it cost 80 ms of CPU, as much as the whole of a 2 s closed-loop
    run. Frozen, they are not walked, and a full collection looks only at what the run made.
    Nothing is collected on entry (in a large process, a test session, that would itself stall
    every thread for as long); garbage frozen with the rest is collected after the run. Runs at
    the same time share one freeze, from the first one's start to the last one's end.

    A process that keeps what lives now frozen until it ends (a campaign's pool worker, with
    what it inherited) says so with ``for_good``: runs then leave the freeze as it is, since
    ``gc.unfreeze`` would let every frozen object back in. (``gc.get_freeze_count`` could tell,
    but it walks every frozen object: 18 ms in a worker, a fifth of a closed-loop run.)"""

    def __init__(self):
        self._lock = threading.Lock()
        self._runs = 0
        self._for_good = False

    def for_good(self) -> None:
        """Freeze what lives now until the process ends."""
        with self._lock:
            gc.freeze()
            self._for_good = True

    def __enter__(self):
        with self._lock:
            self._runs += 1
            if self._runs == 1 and not self._for_good:
                gc.freeze()

    def __exit__(self, *exc):
        with self._lock:
            self._runs -= 1
            if self._runs == 0 and not self._for_good:
                gc.unfreeze()


FROZEN = _FrozenHeap()
