"""The emulator's end of the bus: valve commands in, sensor and status frames out.

Fail-safe: when no valid valve command has arrived for the command timeout, the duties are
zero, as the real power stages switch off when their driver stops hearing the ECU.
"""

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from epc_hil.codec.database import STATUS_NAMES, Matrix, load
from epc_hil.codec.frames import Node, Receiver, Transmitter
from epc_hil.errors import EpcHilError
from epc_hil.plant.state import INPUT_NAMES, N_INPUTS, SIGNAL_NAMES

_MAX_REQUESTS = 256  # control requests held between two pops; older ones are dropped and counted


@dataclass(frozen=True)
class ControlRequest:
    request: str  # a name of the control signal's value table: "Run", "Pause", "Reset", ...
    event_id: int
    t: float


class PlantCodec(Node):
    """Receives commands and control requests, sends the sensor and status frames when due."""

    def __init__(self, matrix: Matrix | None = None, *, command_timeout: float | None = None,
                 seed: int | None = None):
        self.matrix = m = matrix or load()
        self.command_timeout = command_timeout if command_timeout is not None else m.command_timeout
        if not self.command_timeout > 0.0:
            raise EpcHilError(f"command timeout must be positive, not {self.command_timeout}")
        tx_messages = m.messages_of(m.signals, m.status)
        self.sender = tx_messages[0].sender if tx_messages else None  # this side's DBC node
        own = m.addresses.get(self.sender)
        self.receiver = Receiver(m, m.inputs + m.control, own)
        self.transmitter = Transmitter(m, m.signals + m.status, seed)
        # ``message_of(frame)``: the name of the message a frame of this side's was sent as ("" if
        # none). The transmitter's own, bound once: bus faults and the loop name every frame.
        self.message_of = self.transmitter.message_of
        # Per received message, worked out once: which of its values are duties, as (value's
        # position, index of the duties) pairs (None if it carries none), the other command
        # messages, and where its control request and event id lie among its values (or -1).
        # A binding's section is told by its name: each section has its own names.
        duties = {name: tuple((k, INPUT_NAMES.index(b.name)) for k, b in enumerate(box.bindings)
                              if b.name in INPUT_NAMES)
                  for name, box in self.receiver.inboxes.items()}
        self._command_boxes = tuple(box for name, box in self.receiver.inboxes.items() if duties[name])
        self._routes = {}
        for name, box in self.receiver.inboxes.items():
            names = [b.name for b in box.bindings]
            self._routes[name] = (duties[name] or None, tuple(b for b in self._command_boxes if b is not box),
                                  names.index("request") if "request" in names else -1,
                                  names.index("event_id") if "event_id" in names else -1)
        # Per message: the signal indices it carries, or the status names (the loader made
        # sure a message carries one kind only).
        self._sources = {}
        for name, box in self.transmitter.outboxes.items():
            carries_status = box.bindings[0].name in STATUS_NAMES
            self._sources[name] = ([b.name if carries_status else SIGNAL_NAMES.index(b.name)
                                    for b in box.bindings], carries_status)
        self._run_states = {v: k for k, v in m.choices.get("run_state", {}).items()}
        self._requests = m.choices.get("request", {})
        # The duties handed out by ``command``: a new vector for each new command applied, never
        # written after, so that both callers of a period may hold it without a copy.
        self._u = self._off = np.zeros(N_INPUTS)
        self._duties = [0.0] * N_INPUTS  # ``_u`` as a list, to build the next one from
        # The values ``_duties`` were last built from: the receiver hands out the same tuple for
        # frames whose values repeat (most command frames), whose duties are then in place.
        self._applied: tuple[float, ...] | None = None
        self._t_valid: float | None = None  # arrival of the oldest of the command messages' newest frames
        self._timed_out = True
        self.timeouts = 0
        self.requests: deque[ControlRequest] = deque(maxlen=_MAX_REQUESTS)
        self.requests_dropped = 0

    @property
    def sent_messages(self) -> frozenset[str]:
        return frozenset(self.transmitter.outboxes)

    def apply_tx(self, settings: dict[str, dict]) -> None:
        """Set every message's bus-fault hooks: defaults, then the entries of ``settings``."""
        self.transmitter.apply(settings)

    def receive(self, msg: can.Message, t: float) -> None:
        """Take one frame from the bus at time ``t``; never raises, every frame is counted."""
        result = self.receiver.receive(msg, t)
        if result is None:
            return
        box, values = result
        to_duties, others, k_request, k_event = self._routes[box.message.name]
        if to_duties is not None:
            if values is not self._applied:
                duties = self._duties.copy()  # plain floats: numpy's item writes cost more than one array
                for k, slot in to_duties:
                    duties[slot] = values[k]
                self._duties, self._u, self._applied = duties, np.array(duties), values
            t_valid = t  # the command is as old as the oldest of its messages' newest frames
            for other in others:
                if other.t_last is None:
                    t_valid = None
                    break
                t_valid = min(t_valid, other.t_last)
            self._t_valid = t_valid
        if k_request >= 0:
            request = self._requests.get(round(values[k_request]), str(round(values[k_request])))
            if request != "None":
                if len(self.requests) == _MAX_REQUESTS:
                    self.requests_dropped += 1
                self.requests.append(ControlRequest(request, round(values[k_event]) if k_event >= 0 else 0, t))

    def pop_requests(self) -> list[ControlRequest]:
        """The control requests received since the last call, oldest first."""
        if not self.requests:  # as in almost every period
            return []
        popped = list(self.requests)
        self.requests.clear()
        return popped

    @property
    def t_command(self) -> float | None:
        """Arrival time of the newest valid command frame (None before the first)."""
        return max((box.t_last for box in self._command_boxes if box.t_last is not None), default=None)

    def command(self, t: float) -> tuple[np.ndarray, bool]:
        """The newest valid duties (4, in [0, 1]) and False; zeros and True once the command
        timeout has run out, and before the first valid command. ``timeouts`` counts the events."""
        # Every command message must be fresh: a half-updated command set is no command.
        timed_out = self._t_valid is None or t - self._t_valid > self.command_timeout
        if timed_out and not self._timed_out:
            self.timeouts += 1
        self._timed_out = timed_out
        return (self._off if timed_out else self._u), timed_out

    def frames_due(self, t: float, signals: np.ndarray, status: dict | Callable[[], dict] | None = None
                   ) -> list[can.Message]:
        """The sensor and status frames due at time ``t``, sealed with counter and CRC.

        ``signals`` is in ``SIGNAL_NAMES`` order (after any sensor faults). ``status`` holds
        the runtime's entries of ``STATUS_NAMES`` (run_state as a number or a value-table
        name), or is a function giving them, called only in a period that sends a status
        frame; the codec fills sim_time, cmd_timed_out, cmd_timeouts and protection_errors.
        """
        due = self.transmitter.due(t)
        if not due:
            return []
        return self._encode(due, t, signals, status)

    def frames_asked(self, pgns, t: float, signals: np.ndarray, status: dict | Callable[[], dict] | None = None,
                     sent=()) -> list[can.Message]:
        """The frames of the broadcast PGNs a J1939 request asked for (``by_pgn``), now, whatever
        their schedule, sealed like the cyclic ones; none of a message among ``sent``, this
        period's frames, whose cyclic frame is the answer."""
        ids = {f.arbitration_id for f in sent}
        boxes = [box for box in (self.transmitter.outboxes[self.by_pgn[pgn]] for pgn in pgns)
                 if box.arbitration_id not in ids]
        return self._encode(boxes, t, signals, status) if boxes else []

    def _encode(self, boxes, t: float, signals: np.ndarray, status: dict | Callable[[], dict] | None
                ) -> list[can.Message]:
        frames = []
        sensed = signals.tolist()  # plain floats: arithmetic on numpy scalars costs more
        merged = None
        for box in boxes:
            sources, carries_status = self._sources[box.message.name]
            if carries_status and merged is None:
                merged = self._status(t, (status() if callable(status) else status) or {})
            values = [merged[s] for s in sources] if carries_status else [sensed[s] for s in sources]
            frame = self.transmitter.encode(box, values, t)
            if frame is not None:
                frames.append(frame)
        return frames

    def status_frames(self, t: float, status: dict | None = None) -> list[can.Message]:
        """Every status frame now, whatever the schedule, sealed like the cyclic ones: a run's
        last word goes out when the run ends, not when the next slot would have come."""
        merged = self._status(t, status or {})
        frames = []
        for name, (sources, carries_status) in self._sources.items():
            if carries_status:
                frame = self.transmitter.encode(self.transmitter.outboxes[name], [merged[s] for s in sources], t)
                if frame is not None:
                    frames.append(frame)
        return frames

    def _status(self, t: float, status: dict) -> dict:
        """The runtime's status over the codec's own figures and zeros for anything not given."""
        merged = {"sim_time": t, "cmd_timed_out": self._timed_out, "cmd_timeouts": self.timeouts,
                  "protection_errors": self.protection_errors, "run_state": 0, "rt_factor": 0.0,
                  "overruns": 0, "rx_lost": 0, "active_faults": 0, **status}
        state = merged["run_state"]
        if isinstance(state, str):
            if state not in self._run_states:
                raise EpcHilError(f"run state {state!r} is not in the value table ({', '.join(self._run_states)})")
            merged["run_state"] = self._run_states[state]
        return merged

    def start(self, t: float) -> None:
        """The cyclic frames start at ``t``, each at its start delay after it (the J1939 node
        let the application on the bus), so that they stay staggered."""
        self.transmitter.start(t)

    def readdress(self, address: int) -> None:
        """Send from J1939 source address ``address`` from now on (the node claimed another)."""
        self.transmitter.readdress(address)
        self.receiver.own_address = address

    def reset(self) -> None:
        """Forget the command, the alive counters and the schedule, as a power cycle would.

        Frame counts, timeout events and the bus-fault settings are kept: they belong to the run.
        """
        self._u, self._duties, self._applied, self._t_valid = self._off, [0.0] * N_INPUTS, None, None
        self._timed_out = True
        self.receiver.reset()
        self.transmitter.reset()
        self.requests.clear()
