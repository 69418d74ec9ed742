"""The emulator's end of the bus: valve commands in, sensor and status frames out.

Fail-safe: when no valid valve command has arrived for the command timeout, the duties are
zero, as the real power stages switch off when their driver stops hearing the ECU.
"""

from collections import deque
from dataclasses import dataclass

import can
import numpy as np

from epc_hil.codec.database import Matrix, load
from epc_hil.codec.frames import Receiver, Transmitter, TxSettings
from epc_hil.errors import EpcHilError
from epc_hil.plant.state import INPUT_NAMES, N_INPUTS, SIGNAL_NAMES

_MAX_REQUESTS = 256  # control requests held between two pops; older ones are dropped and counted


@dataclass(frozen=True)
class CommandState:
    """What ``PlantCodec.command`` knows beside the duties."""

    timed_out: bool  # True also before the first valid command
    t_arrival: float | None  # arrival of the newest valid command frame
    timeouts: int  # timeout events so far, each counted once when it begins


@dataclass(frozen=True)
class ControlRequest:
    request: str  # a name of the control signal's value table: "Run", "Pause", "Reset", ...
    event_id: int
    t: float


class PlantCodec:
    """Receives commands and control requests, sends the sensor and status frames when due."""

    def __init__(self, matrix: Matrix | None = None, *, command_timeout: float | None = None,
                 seed: int | None = None):
        self.matrix = m = matrix or load()
        self.command_timeout = command_timeout if command_timeout is not None else m.command_timeout
        if not self.command_timeout > 0.0:
            raise EpcHilError(f"command timeout must be positive, not {self.command_timeout}")
        tx_messages = m.messages_of(m.signals, m.status)
        own = m.addresses.get(tx_messages[0].sender) if tx_messages else None
        self.receiver = Receiver(m, m.inputs + m.control, own)
        self.transmitter = Transmitter(m, m.signals + m.status, seed)
        self._input_slots = {name: [INPUT_NAMES.index(b.name) if b in m.inputs else -1 for b in box.bindings]
                             for name, box in self.receiver.inboxes.items()}
        self._command_boxes = tuple(box for box in self.receiver.inboxes.values()
                                    if any(b in m.inputs for b in box.bindings))
        self._sources = {name: [SIGNAL_NAMES.index(b.name) if b in m.signals else b.name for b in box.bindings]
                         for name, box in self.transmitter.outboxes.items()}
        self._run_states = {v: k for k, v in m.choices.get("run_state", {}).items()}
        self._requests = m.choices.get("request", {})
        self._u = np.zeros(N_INPUTS)
        self._timed_out = True
        self.timeouts = 0
        self.requests: deque[ControlRequest] = deque(maxlen=_MAX_REQUESTS)
        self.requests_dropped = 0

    @property
    def counts(self) -> dict[str, int]:
        """Received frames by outcome (``epc_hil.codec.frames.OUTCOMES``)."""
        return self.receiver.counts

    @property
    def protection_errors(self) -> int:
        return self.receiver.protection_errors

    @property
    def tx_settings(self) -> dict[str, TxSettings]:
        """Bus-fault hooks by message name, for every message this side sends."""
        return self.transmitter.settings

    def receive(self, msg: can.Message, t: float) -> None:
        """Take one frame from the bus at time ``t``; never raises, every frame is counted."""
        result = self.receiver.receive(msg, t)
        if result is None:
            return
        box, values = result
        request = None
        for slot, b, value in zip(self._input_slots[box.message.name], box.bindings, values):
            if slot >= 0:
                self._u[slot] = value
            elif b.name == "request":
                request = self._requests.get(round(value), str(round(value)))
        if request not in (None, "None"):
            event = dict(zip((b.name for b in box.bindings), values)).get("event_id", 0)
            if len(self.requests) == _MAX_REQUESTS:
                self.requests_dropped += 1
            self.requests.append(ControlRequest(request, round(event), t))

    def pop_requests(self) -> list[ControlRequest]:
        """The control requests received since the last call, oldest first."""
        popped = list(self.requests)
        self.requests.clear()
        return popped

    def command(self, t: float) -> tuple[np.ndarray, CommandState]:
        """The newest valid duties (4, in [0, 1]), or zeros once the command timeout has run out."""
        arrivals = [box.t_last for box in self._command_boxes]
        newest = max((a for a in arrivals if a is not None), default=None)
        # Every command message must be fresh: a half-updated command set is no command.
        timed_out = None in arrivals or t - min(arrivals) > self.command_timeout
        if timed_out and not self._timed_out and newest is not None:
            self.timeouts += 1
        self._timed_out = timed_out
        duties = np.zeros(N_INPUTS) if timed_out else self._u.copy()
        return duties, CommandState(timed_out, newest, self.timeouts)

    def frames_due(self, t: float, signals: np.ndarray, status: dict | None = None) -> list[can.Message]:
        """The sensor and status frames due at time ``t``, sealed with counter and CRC.

        ``signals`` is in ``SIGNAL_NAMES`` order (after any sensor faults). ``status`` holds
        the runtime's entries of ``STATUS_NAMES`` (run_state as a number or a value-table
        name); the codec fills sim_time, cmd_timed_out, cmd_timeouts and protection_errors.
        """
        frames = []
        values_of_status = None
        for box in self.transmitter.due(t):
            sources = self._sources[box.message.name]
            if any(isinstance(s, str) for s in sources) and values_of_status is None:
                values_of_status = self._status(t, status or {})
            values = [signals[s] if isinstance(s, int) else values_of_status[s] for s in sources]
            frame = self.transmitter.encode(box, values, t)
            if frame is not None:
                frames.append(frame)
        return frames

    def _status(self, t: float, status: dict) -> dict:
        merged = {"sim_time": t, "cmd_timed_out": float(self._timed_out), "cmd_timeouts": self.timeouts,
                  "protection_errors": self.protection_errors, "run_state": 0, "rt_factor": 0.0,
                  "overruns": 0, "active_faults": 0}
        merged.update(status)
        state = merged["run_state"]
        if isinstance(state, str):
            if state not in self._run_states:
                raise EpcHilError(f"run state {state!r} is not in the value table ({', '.join(self._run_states)})")
            merged["run_state"] = self._run_states[state]
        return merged

    def reset(self) -> None:
        """Forget the command, the alive counters and the schedule, as a power cycle would.

        Frame counts, timeout events and the bus-fault settings are kept: they belong to the run.
        """
        self._u[:] = 0.0
        self._timed_out = True
        for box in self.receiver.inboxes.values():
            box.last_counter = box.t_last = None
        self.transmitter.reset()
        self.requests.clear()
