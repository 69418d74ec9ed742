"""A python-can ``virtual`` bus for the lock-step runs, at a fraction of the cost per frame.

python-can's ``VirtualBus`` deep-copies every frame for every receiver (about as costly as
everything else a closed-loop period does with the frame) and receives through its general
polling loop. ``LockstepBus`` is the same bus on the same channels, so that any ``virtual`` bus
of the process sees its frames and it theirs, with a flat copy of each frame's fields instead
(the receiver still gets a frame of its own) and a receive that takes what is queued without
waiting, or locking, when asked not to wait. What travels is unchanged: the same frames in the
same order, and a receiver waiting in another thread is woken as before.
"""

import time

import can
from can.interfaces.virtual import VirtualBus

_new_message = can.Message.__new__


class LockstepBus(VirtualBus):
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            self._check_if_open()  # raises: the bus is shut down
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        for rx_queue in self.channel:
            if rx_queue is self.queue and not self.receive_own_messages:
                continue
            frame = _copy(msg, timestamp, self.channel_id, rx_queue is not self.queue)
            if rx_queue.maxsize:
                rx_queue.put_nowait(frame)  # a bounded queue: Full when it is
                continue
            # An unbounded queue's put, without the Python layers of Queue.put and
            # Condition.notify around its lock (most of a frame's cost on this bus): the frame
            # goes in under the queue's lock, and a receiver waiting on it is woken.
            with rx_queue.mutex:
                rx_queue.queue.append(frame)
                rx_queue.unfinished_tasks += 1
                if rx_queue.not_empty._waiters:
                    rx_queue.not_empty.notify()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if timeout != 0 or self._filters or self.queue.maxsize:  # a bounded queue's senders wait on get
            return super().recv(timeout)
        if not self._open:
            self._check_if_open()
        # Only this bus takes from its queue (others append, atomically): what is there now
        # stays there for the popleft.
        queued = self.queue.queue
        return queued.popleft() if queued else None


def _copy(msg: can.Message, timestamp: float, channel, is_rx: bool) -> can.Message:
    """``msg`` as a receiver gets it: every field set as ``can.Message(...)`` sets it from
    ``msg``'s (a bytearray's data shared, as there), without the cost of its thirteen keyword
    arguments."""
    frame = _new_message(can.Message)
    frame.timestamp, frame.channel, frame.is_rx = timestamp, channel, is_rx
    frame.arbitration_id, frame.is_extended_id, frame.dlc = msg.arbitration_id, msg.is_extended_id, msg.dlc
    frame.is_remote_frame, frame.is_error_frame = msg.is_remote_frame, msg.is_error_frame
    data = msg.data
    if msg.is_remote_frame or data is None:
        data = bytearray()
    elif not isinstance(data, bytearray):
        data = bytearray(data)
    frame.data = data
    frame.is_fd, frame.bitrate_switch = msg.is_fd, msg.bitrate_switch
    frame.error_state_indicator = msg.error_state_indicator
    return frame
