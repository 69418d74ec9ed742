import queue
import threading

import can
import pytest

from epc_hil.runtime.bus import private_channel
from epc_hil.runtime.virtual import LockstepBus

FIELDS = ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "channel", "dlc", "data",
          "is_fd", "is_rx", "bitrate_switch", "error_state_indicator")
FRAMES = [
    can.Message(arbitration_id=0x0CFF1003, data=bytes(range(8))),
    can.Message(arbitration_id=0x123, is_extended_id=False, data=[1, 2, 3]),
    can.Message(arbitration_id=0x18FF0001, is_remote_frame=True, dlc=4),
    can.Message(arbitration_id=0x18FF0002, is_fd=True, bitrate_switch=True, error_state_indicator=True,
                data=bytes(range(12))),
    can.Message(arbitration_id=0x20000004, is_error_frame=True, dlc=8, data=bytes(8)),
]


def fields(msg: can.Message) -> dict:
    return {name: getattr(msg, name) for name in FIELDS}


@pytest.fixture
def channel():
    return private_channel("test-virtual")


def test_a_receiver_gets_of_every_frame_what_python_cans_virtual_bus_delivers_in_a_frame_of_its_own(channel):
    theirs, ours = can.Bus(interface="virtual", channel=channel), LockstepBus(channel=channel)
    reference = can.Bus(interface="virtual", channel=channel + "-reference")
    listener = can.Bus(interface="virtual", channel=channel + "-reference")
    try:
        for frame in FRAMES:
            ours.send(frame)
            reference.send(frame)
            got, expected = theirs.recv(timeout=0), listener.recv(timeout=0)
            assert got is not frame and got.data is not None
            assert fields(got) == {**fields(expected), "channel": channel}
            assert type(got.data) is bytearray
        assert theirs.recv(timeout=0) is None
    finally:
        for bus in (theirs, ours, reference, listener):
            bus.shutdown()


def test_frames_keep_their_order_both_ways_and_a_bus_does_not_hear_itself(channel):
    a, b = LockstepBus(channel=channel), LockstepBus(channel=channel)
    try:
        for k in range(5):
            a.send(can.Message(arbitration_id=k, data=[k]))
        b.send(can.Message(arbitration_id=99))
        assert [b.recv(timeout=0).arbitration_id for _ in range(5)] == list(range(5))
        assert b.recv(timeout=0) is None
        assert a.recv(timeout=0).arbitration_id == 99
        assert a.recv(timeout=0) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_a_receiver_waiting_in_another_thread_is_woken_by_a_frame(channel):
    """python-can's receive with a timeout waits on its queue's condition: a send must wake it,
    not leave the frame for the end of its wait."""
    waiting, sender = can.Bus(interface="virtual", channel=channel), LockstepBus(channel=channel)
    got = []
    receiver = threading.Thread(target=lambda: got.append(waiting.recv(timeout=600)))
    try:
        receiver.start()
        while not waiting.queue.not_empty._waiters:  # it waits
            threading.Event().wait(0.001)
        sender.send(can.Message(arbitration_id=7, data=[7]))
        receiver.join(timeout=60)
        assert not receiver.is_alive(), "the receiver was not woken"
        assert got[0].arbitration_id == 7 and got[0].is_rx
    finally:
        sender.send(can.Message(arbitration_id=8))  # a receiver still waiting ends
        receiver.join()
        waiting.shutdown()
        sender.shutdown()


def test_a_full_bounded_queue_refuses_the_frame_and_a_closed_bus_neither_sends_nor_receives(channel):
    bounded, sender = can.Bus(interface="virtual", channel=channel, rx_queue_size=1), LockstepBus(channel=channel)
    try:
        sender.send(can.Message(arbitration_id=1))
        with pytest.raises(queue.Full):
            sender.send(can.Message(arbitration_id=2))
        assert bounded.recv(timeout=0).arbitration_id == 1
    finally:
        bounded.shutdown()
        sender.shutdown()
    with pytest.raises(can.CanOperationError):
        sender.send(can.Message(arbitration_id=3))
    with pytest.raises(can.CanOperationError):
        sender.recv(timeout=0)
