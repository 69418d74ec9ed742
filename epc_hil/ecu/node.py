"""The reference ECU as a node on a CAN bus: it speaks only through the CAN matrix.

Each period: read every frame waiting (the codec checks counter and CRC), hand the valid
sensor values and the failed frames to the ECU logic, then send the valve command frame.
"""

import time
from collections.abc import Callable

import can
import numpy as np

from epc_hil.codec.database import j1939_pgn
from epc_hil.codec.ecu_side import EcuCodec
from epc_hil.codec.frames import PROTECTION_ERRORS
from epc_hil.ecu.controller import ClutchEcu
from epc_hil.ecu.recording import EcuRecording
from epc_hil.j1939.node import node_for
from epc_hil.plant.state import SIGNAL_NAMES


class EcuNode:
    """``ecu`` on ``bus`` through ``codec``; ``tick(t)`` is one period, ``run`` paces them."""

    def __init__(self, bus: can.BusABC, ecu: ClutchEcu, codec: EcuCodec | None = None,
                 recording: EcuRecording | None = None, network: bool = False):
        self.bus, self.ecu = bus, ecu
        self.codec = codec or EcuCodec()
        self.recording = recording
        self.duties = np.zeros(4)
        self.frames_out = 0
        m = self.codec.matrix
        # Failed frames are named by message: by J1939 PGN, whatever address sent them.
        self._names = {(m.pgn if m.is_extended else m.frame_id): m.name for m in m.messages.values()}
        # Each inbox's message name and the plant signals it carries: (value's position, name).
        slots = self.codec.slots
        self._carried = {box: (name, tuple((k, SIGNAL_NAMES[s]) for k, s in enumerate(slots[name])
                                           if isinstance(s, int)))
                         for name, box in self.codec.receiver.inboxes.items()}
        # Each inbox's last values and the ECU's dict of them. The receiver hands out the same
        # tuple again when a frame's values repeat the last one's (most do): so the dict too.
        self._sensed: dict = {}
        # With ``network``, a J1939 node (when the mapping gives the ECU a NAME): it claims its
        # address before it commands, reads the actuator's DM1, found by the actuator's NAME,
        # and answers requests for its command messages.
        self.j1939 = node_for(self.codec, answers=True) if network else None
        senders = {box.message.sender for box in self.codec.receiver.inboxes.values()}
        self._actuator = next((m.j1939[s] for s in senders if s in m.j1939), None)
        self._dm1: tuple | None = None

    @property
    def period(self) -> float:
        """The command frame's cycle time from the CAN matrix."""
        return min(box.message.cycle_time for box in self.codec.transmitter.outboxes.values())

    def _name(self, msg: can.Message) -> str:
        key = j1939_pgn(msg.arbitration_id)[0] if msg.is_extended_id else msg.arbitration_id
        return self._names.get(key, f"0x{msg.arbitration_id:X}")

    def receive(self, t: float, msg: can.Message) -> None:
        """One frame from the bus."""
        if self.j1939 is not None and self.j1939.receive(msg, t):
            self._diagnostics(t)
            return
        taken = self.codec.take(msg, t)
        if taken is not None:
            box, values = taken
            message, carried = self._carried[box]
            sensed = self._sensed.get(box)
            if sensed is None or sensed[0] is not values:
                named = {}
                for k, name in carried:  # a loop: a comprehension costs a function call more
                    named[name] = values[k]
                sensed = self._sensed[box] = values, named
            self.ecu.sensors(t, sensed[1], message)
            return
        # Each frame ends in exactly one outcome, the receiver's last.
        outcome = self.codec.receiver.last_outcome
        if outcome in PROTECTION_ERRORS:
            self.ecu.protection_error(t, self._name(msg), outcome)

    def _diagnostics(self, t: float) -> None:
        """Hand the actuator's DM1 to the ECU when what it says has changed, and tell its watch
        each time one arrives."""
        if self._actuator is None:
            return
        node = self.j1939
        address = node.address_of(self._actuator.name, self._actuator.address)
        if address not in node.heard:
            return
        if node.heard_at[address] == t:
            self.ecu.watch.dm1_heard(t)
        dm1 = (node.heard_lamps[address], tuple(node.heard[address]))
        if dm1 != self._dm1:
            self._dm1 = dm1
            self.ecu.diagnostics(t, *dm1)

    def drain(self, t: float) -> None:
        while (msg := self.bus.recv(timeout=0)) is not None:
            self.receive(t, msg)

    def tick(self, t: float) -> None:
        """One period at ``t``: read what came, decide, send the command."""
        self.drain(t)
        self.send(t, self.ecu.step(t))
        if self.recording is not None:
            self.recording.add(t, self.ecu.x_set, self.ecu.seen, self.duties, self.ecu.phase)

    def send(self, t: float, duties: np.ndarray) -> None:
        """The command frame(s) carrying ``duties``, with counter and CRC, once the ECU's J1939
        address is claimed (its network-management frames go first)."""
        self.duties = duties
        j1939 = self.j1939
        if j1939 is None:
            frames = self.codec.command_frames(duties, t)
        else:
            frames = j1939.frames_due(t)
            if j1939.may_transmit(t):
                j1939.pop_asked()  # every command message goes out each tick: that is the answer
                frames += self.codec.command_frames(duties, t)
        for frame in frames:
            self.bus.send(frame)
            self.frames_out += 1

    def run(self, duration: float = float("inf"), period: float | None = None,
            until_finished: bool = False, on_tick: Callable[["EcuNode", float], None] | None = None,
            stop: Callable[[], bool] = lambda: False, clock: Callable[[], float] | None = None) -> float:
        """Tick every ``period`` s of the monotonic clock (sleep-paced: a controller's few
        milliseconds of jitter are what real ECUs have too); returns the time run.

        ``clock`` gives the ECU's time (default: seconds since the start); a test bench sharing
        one machine with the emulator may hand it the emulator's simulated time instead.
        """
        period = period or self.period
        t0 = next_at = time.monotonic()
        clock = clock or (lambda: time.monotonic() - t0)
        t = clock()
        while t < duration and not stop() and not (until_finished and self.ecu.finished):
            self.tick(t)
            if on_tick is not None:
                on_tick(self, t)
            next_at += period
            now = time.monotonic()
            next_at = max(next_at, now)  # late: resynchronise rather than burst frames
            time.sleep(next_at - now)
            t = clock()
        return t
