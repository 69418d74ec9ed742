import time

import can
import pytest

from epc_hil.codec import PlantCodec
from epc_hil.plant.params import load_params
from epc_hil.plant.cases import initial_state
from epc_hil.solver import make_stepper
from epc_hil.runtime.bus import CAN_ERR_BUSOFF, BusLink
from epc_hil.runtime.clock import VirtualClock
from epc_hil.runtime.loop import PeriodLoop


class FlakyBus(can.BusABC):
    """A virtual bus whose send and receive raise CanError while ``broken`` is set."""

    def __init__(self, channel, broken=False):
        self._inner = can.Bus(interface="virtual", channel=channel)
        self.broken = broken
        super().__init__(channel=channel)

    def send(self, msg, timeout=None):
        if self.broken:
            raise can.CanOperationError("Failed to transmit: Network is down", 100)
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        if self.broken:
            raise can.CanOperationError("Failed to receive: Network is down", 100)
        return self._inner.recv(timeout), False

    def shutdown(self):
        self._inner.shutdown()
        super().shutdown()


class Adapter:
    """Opens FlakyBus instances; ``present`` False makes opening fail like a pulled-out adapter."""

    def __init__(self, channel):
        self.channel, self.present, self.opened = channel, True, []

    def open(self):
        if not self.present:
            raise can.CanInitializationError("No such device")
        self.opened.append(FlakyBus(self.channel))
        return self.opened[-1]


@pytest.fixture
def rig(request):
    channel = request.node.name
    adapter = Adapter(channel)
    events = []
    link = BusLink(adapter.open, lambda t, text: events.append((t, text)))
    peer = can.Bus(interface="virtual", channel=channel)
    yield adapter, link, peer, events
    link.close()
    peer.shutdown()


def frame(n=0):
    return can.Message(arbitration_id=0x100 + n, data=[n], is_extended_id=False)


def test_frames_pass_both_ways_while_the_bus_is_up(rig):
    adapter, link, peer, _ = rig
    peer.send(frame(1))
    peer.send(frame(2))
    assert [m.arbitration_id for m, _ in link.drain(0.0)] == [0x101, 0x102]
    assert link.send(0.0, frame(3))
    assert peer.recv(1.0).arbitration_id == 0x103


def test_a_failing_receive_loses_the_bus_without_raising_and_reconnects_after_back_off(rig):
    adapter, link, peer, events = rig
    adapter.opened[-1].broken = True
    assert link.drain(1.0) == []
    assert not link.up and link.counts["disconnects"] == 1
    assert "bus lost" in events[-1][1]
    assert link.drain(1.05) == [] and not link.up  # back-off of 0.1 s not over yet
    link.drain(1.1)
    assert link.up and link.counts["reconnects"] == 1 and events[-1][1] == "bus back"
    peer.send(frame(4))
    assert [m.arbitration_id for m, _ in link.drain(1.2)] == [0x104]


def test_nothing_queues_while_the_bus_is_gone(rig):
    adapter, link, peer, _ = rig
    adapter.opened[-1].broken = True
    link.drain(0.0)
    adapter.present = False
    for k in range(1000):
        assert link.send(0.001 * k, frame()) is False
    assert link.counts["dropped_while_down"] == 1000
    adapter.present = True
    link.drain(10.0)
    assert link.up
    assert peer.recv(0.05) is None  # none of the dropped frames comes out after reconnecting


def test_back_off_doubles_while_the_adapter_stays_away_up_to_its_cap(rig):
    adapter, link, _, events = rig
    adapter.opened[-1].broken = True
    link.drain(0.0)
    adapter.present = False
    t = 0.0
    for _ in range(10):
        t = link._retry_at
        link.drain(t)
    waits = [float(text.split("next try in ")[1].split(" s")[0]) for _, text in events[1:]]
    assert waits[:4] == [0.2, 0.4, 0.8, 1.6]
    assert max(waits) == 5.0
    assert not link.up


def test_a_single_failed_send_drops_that_frame_but_keeps_the_bus(rig):
    adapter, link, peer, _ = rig
    adapter.opened[-1].broken = True
    assert link.send(0.0, frame()) is False
    adapter.opened[-1].broken = False
    assert link.send(0.001, frame(5)) is True
    assert link.up and link.counts["send_errors"] == 1 and link.counts["disconnects"] == 0
    assert peer.recv(1.0).arbitration_id == 0x105


def test_sends_failing_for_longer_than_down_after_lose_the_bus(rig):
    adapter, link, _, _ = rig
    adapter.opened[-1].broken = True
    for k in range(101):
        link.send(0.001 * k, frame())
    assert not link.up and link.counts["disconnects"] == 1


def test_error_frames_and_bus_off_are_counted_not_passed_on(rig):
    adapter, link, peer, events = rig
    peer.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=[0] * 8))
    peer.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=[0] * 8))
    peer.send(frame(6))
    assert [m.arbitration_id for m, _ in link.drain(0.0)] == [0x106]
    assert link.counts["error_frames"] == 2 and link.counts["bus_off"] == 1
    assert link.up
    assert "bus-off" in events[-1][1]


def test_a_flood_of_bus_off_error_frames_prints_a_line_a_second(rig):
    adapter, link, peer, events = rig
    for k in range(3000):  # 3 s of one bus-off per period
        peer.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=[0] * 8))
        link.drain(k * 1e-3)
    lines = [text for _, text in events if "bus-off" in text]
    assert link.counts["bus_off"] == 3000
    assert len(lines) == 3
    assert lines[1] == "bus-off reported by the controller (999 more in the last 1 s)"


def test_drained_frames_carry_their_arrival_mapped_from_their_receive_stamps(rig):
    adapter, link, peer, _ = rig
    peer.send(frame(1))
    time.sleep(0.02)
    peer.send(frame(2))
    now = time.time()
    (first, t1), (second, t2) = link.drain(5.0, lambda stamp: stamp - now + 5.0)
    assert t2 - t1 == pytest.approx(second.timestamp - first.timestamp) and t2 - t1 >= 0.02
    assert t1 < t2 <= 5.0
    assert link.counts["untimed"] == 0


def test_a_frame_without_a_usable_stamp_is_timed_at_the_drain_and_counted(rig):
    adapter, link, peer, _ = rig
    stamps = {1: 0.0, 2: 1.0, 3: time.time() + 60.0}  # none, another epoch, a clock ahead
    bus = adapter.opened[-1]
    receive = bus._recv_internal

    def restamped(timeout):
        msg, filtered = receive(timeout)
        if msg is not None:
            msg.timestamp = stamps[msg.arbitration_id & 0xFF]
        return msg, filtered

    bus._recv_internal = restamped
    for k in stamps:
        peer.send(frame(k))
    got = link.drain(2.0, lambda stamp: stamp - time.time() + 2.0)
    assert [t for _, t in got] == [2.0, 2.0, 2.0]
    assert link.counts["untimed"] == 2  # the one ahead is held at the drain, not counted


def test_the_plant_runs_on_while_the_bus_is_gone_and_frames_resume_after_reconnecting(rig):
    adapter, link, peer, events = rig
    stepper = make_stepper("realtime", load_params(), initial_state("engaged"))
    emulator = PeriodLoop(link, PlantCodec(seed=0), stepper, VirtualClock(1e-3))

    def frames_at_peer():
        n = 0
        while peer.recv(timeout=0) is not None:
            n += 1
        return n

    for _ in range(50):
        emulator.step()
    assert frames_at_peer() > 10
    adapter.opened[-1].broken, adapter.present = True, False
    for _ in range(500):
        emulator.step()
    assert stepper.t == pytest.approx(0.55)
    assert not link.up and frames_at_peer() == 0
    assert link.counts["dropped_while_down"] > 50
    adapter.present = True
    while not link.up and stepper.t < 10.0:
        emulator.step()
    assert link.up
    for _ in range(50):
        emulator.step()
    assert frames_at_peer() > 10
    bus = emulator.summary()["bus"]
    assert bus["disconnects"] == 1 and bus["reconnects"] == 1


def test_a_bus_that_opens_but_still_fails_is_retried_ever_more_slowly(rig):
    adapter, link, _, events = rig
    t = 0.0
    for _ in range(6):  # the interface is down: opening works, every send fails
        adapter.opened[-1].broken = True
        while link.up:
            link.send(t, frame())
            t += 0.001
        t = link._retry_at
        link.drain(t)
    waits = [float(text.split("retrying in ")[1].split(" s")[0]) for _, text in events if "bus lost" in text]
    assert waits == [0.1, 0.2, 0.4, 0.8, 1.6, 3.2]
    assert link.send(t, frame())  # the interface is up again: frames flow, the back-off restarts
    adapter.opened[-1].broken = True
    link.drain(t)
    assert "retrying in 0.1 s" in events[-1][1]
