"""The controller's end of the bus, the mirror of ``plant_side``: commands out, sensors in.

Used by the reference ECU and by tests; a test host also sends its control requests here.
"""

import math

import can
import numpy as np

from epc_hil.codec.database import Matrix, load
from epc_hil.codec.frames import Inbox, Node, Outbox, Receiver, Transmitter
from epc_hil.errors import EpcHilError
from epc_hil.plant.state import INPUT_NAMES, N_SIGNALS, SIGNAL_NAMES


class EcuCodec(Node):
    """Encodes valve commands with counter and CRC; checks and decodes sensor and status frames."""

    def __init__(self, matrix: Matrix | None = None):
        self.matrix = m = matrix or load()
        self.sender = m.messages_of(m.inputs)[0].sender  # this side's DBC node
        own = m.addresses.get(self.sender)
        self.receiver = Receiver(m, m.signals + m.status, own)
        self.transmitter = Transmitter(m, m.inputs)
        self.host = Transmitter(m, m.control)
        # The newest valid value of each mapped signal (SI) and its arrival time, by signal index:
        # lists of floats, whose item writes cost less than numpy's.
        self.signals = [math.nan] * N_SIGNALS
        self.signal_time = [math.nan] * N_SIGNALS
        self.status: dict[str, float | str] = {}  # newest status; run_state by its value-table name
        # Where each received message's values go: an index of the signal vector, or a status name.
        self.slots = {name: [SIGNAL_NAMES.index(b.name) if b.name in SIGNAL_NAMES else b.name for b in box.bindings]
                       for name, box in self.receiver.inboxes.items()}
        # The same by inbox, split once: (value's position, signal index) and (value's position, status name).
        self._routes = {box: (tuple((k, s) for k, s in enumerate(self.slots[name]) if isinstance(s, int)),
                              tuple((k, s) for k, s in enumerate(self.slots[name]) if not isinstance(s, int)))
                        for name, box in self.receiver.inboxes.items()}
        # Each command message with the duties it carries (indices in ``INPUT_NAMES``), or None
        # when it carries them all in that order: it takes the duties' list as it is.
        self._commands: dict[Outbox, list[int] | None] = {}
        for box in self.transmitter.outboxes.values():
            duties = [INPUT_NAMES.index(b.name) for b in box.bindings]
            self._commands[box] = None if duties == list(range(len(INPUT_NAMES))) else duties
        self._run_states = m.choices.get("run_state", {})
        self._requests = {v: k for k, v in m.choices.get("request", {}).items()}

    def receive(self, msg: can.Message, t: float) -> bool:
        """Take one frame from the bus; True if it updated values. Never raises."""
        return self.take(msg, t) is not None

    def take(self, msg: can.Message, t: float) -> tuple[Inbox, tuple[float, ...]] | None:
        """``receive``, handing out what a frame that updated values brought: its inbox and its
        SI values (``inbox.bindings`` order; ``slots`` says where each went)."""
        result = self.receiver.receive(msg, t)
        if result is None:
            return None
        box, values = result
        to_signals, to_status = self._routes[box]
        signals, signal_time = self.signals, self.signal_time
        for k, slot in to_signals:
            signals[slot] = values[k]
            signal_time[slot] = t
        for k, name in to_status:
            value = values[k]
            self.status[name] = self._run_states.get(round(value), str(round(value))) if name == "run_state" else value
        return result

    def value(self, name: str) -> float:
        """Newest valid value of a plant signal by name (NaN before its first frame)."""
        return self.signals[SIGNAL_NAMES.index(name)]

    def frames_due(self, t: float, duties: np.ndarray) -> list[can.Message]:
        """The command frames due at ``t`` (their GenMsgCycleTime) for duties in ``INPUT_NAMES`` order."""
        return self._encode_all(self.transmitter.due(t), duties, t)

    def command_frames(self, duties: np.ndarray, t: float = 0.0) -> list[can.Message]:
        """Every command frame now, whatever the schedule."""
        return self._encode_all(self.transmitter.outboxes.values(), duties, t)

    def control_frame(self, request: str, event_id: int = 0, t: float = 0.0) -> can.Message:
        """A test host's request to the emulator ("Run", "Pause", "Reset", "TriggerEvent")."""
        if request not in self._requests:
            raise EpcHilError(f"request {request!r} is not in the value table ({', '.join(self._requests)})")
        if len(self.host.outboxes) != 1:
            raise EpcHilError(f"{self.matrix.mapping_path}: [control] must map request and event_id into one message")
        values = {"request": self._requests[request], "event_id": event_id}
        (box,) = self.host.outboxes.values()
        return self.host.encode(box, [values[b.name] for b in box.bindings], t)

    def _encode_all(self, boxes, duties: np.ndarray, t: float) -> list[can.Message]:
        duties = np.asarray(duties, dtype=float).tolist()  # plain floats: arithmetic on numpy scalars costs more
        encode, commands = self.transmitter.encode, self._commands
        frames = []
        for box in boxes:
            order = commands[box]
            frame = encode(box, duties if order is None else [duties[k] for k in order], t)
            if frame is not None:
                frames.append(frame)
        return frames
