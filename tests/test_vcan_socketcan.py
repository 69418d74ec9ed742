"""python-can's socketcan interface on a real kernel vcan0, and its interplay with can-utils."""

import re
import shutil
import subprocess
import time

import can
import pytest

pytestmark = pytest.mark.vcan

FRAME_ID = 0x18FF1234  # 29-bit, as J1939-style ECUs use
PAYLOAD = bytes([0x01, 0x23, 0x45, 0x67, 0x89, 0xAB, 0xCD, 0xEF])


@pytest.fixture
def open_bus(vcan_channel):
    buses = []

    def open_one():
        buses.append(can.Bus(interface="socketcan", channel=vcan_channel))
        return buses[-1]

    yield open_one
    for bus in buses:
        bus.shutdown()


@pytest.fixture
def can_utils():
    missing = [tool for tool in ("cansend", "candump") if shutil.which(tool) is None]
    if missing:
        pytest.fail(
            f"{', '.join(missing)} not found: install Debian's can-utils "
            "(scripts/vcan-run does when it runs as root)",
            pytrace=False,
        )


def _frame():
    return can.Message(arbitration_id=FRAME_ID, is_extended_id=True, data=PAYLOAD)


def test_extended_frame_sent_on_one_bus_arrives_on_another(open_bus, vcan_channel):
    sender, receiver = open_bus(), open_bus()
    sender.send(_frame())
    got = receiver.recv(timeout=2.0)
    assert got is not None, "no frame arrived within 2 s"
    assert (got.arbitration_id, got.is_extended_id, got.dlc) == (FRAME_ID, True, 8)
    assert bytes(got.data) == PAYLOAD
    assert got.channel == vcan_channel


def test_send_periodic_repeats_the_frame_until_stopped(open_bus):
    sender, receiver = open_bus(), open_bus()
    task = sender.send_periodic(_frame(), period=0.01)
    # The broadcast manager's timer lives in the kernel; only a loose count is asked of it.
    received = []
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        msg = receiver.recv(timeout=0.1)
        if msg is not None:
            received.append(msg)
    task.stop()
    assert len(received) >= 10, f"{len(received)} frames in 0.5 s at a 10 ms period"
    assert {(m.arbitration_id, bytes(m.data)) for m in received} == {(FRAME_ID, PAYLOAD)}
    time.sleep(0.05)  # frames sent before stop() reach the socket, then are dropped
    while receiver.recv(timeout=0) is not None:
        pass
    assert receiver.recv(timeout=0.3) is None, "frames still arrive after stop()"


def test_cansend_frame_reaches_python_can(open_bus, can_utils, vcan_channel):
    receiver = open_bus()
    subprocess.run(["cansend", vcan_channel, f"{FRAME_ID:08X}#DEADBEEF"], check=True, timeout=10)
    got = receiver.recv(timeout=2.0)
    assert got is not None, "the frame from cansend did not arrive within 2 s"
    assert (got.arbitration_id, got.is_extended_id) == (FRAME_ID, True)
    assert bytes(got.data) == bytes.fromhex("DEADBEEF")


def test_python_can_frame_is_seen_by_candump(open_bus, can_utils, vcan_channel):
    sender = open_bus()
    candump = subprocess.Popen(
        ["candump", "-L", "-n", "1", vcan_channel], stdout=subprocess.PIPE, text=True
    )
    try:
        # candump gives no sign that it listens: resend until it has logged one frame.
        deadline = time.monotonic() + 5.0
        while candump.poll() is None and time.monotonic() < deadline:
            sender.send(_frame())
            time.sleep(0.05)
        out, _ = candump.communicate(timeout=1.0)
    finally:
        candump.kill()
    assert candump.returncode == 0, "candump logged no frame within 5 s"
    # candump -L: "(seconds.micros) channel ID#DATA"
    logged = rf"\(\d+\.\d+\) {vcan_channel} {FRAME_ID:08X}#{PAYLOAD.hex().upper()}\n"
    assert re.fullmatch(logged, out), out
