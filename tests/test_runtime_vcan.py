"""`epc-hil run` as its own process on a real SocketCAN vcan0, with this test as the ECU.

Inside User-Mode Linux every system call is slow, so the emulator runs at a 4 ms period and
the timing asked of it is loose; what is checked is what travels on the bus.
"""

import re
import signal
import subprocess
import sys
import time

import can
import numpy as np
import pytest

from epc_hil.codec import EcuCodec, load
from epc_hil.plant.state import INPUT_NAMES

pytestmark = [pytest.mark.vcan, pytest.mark.slow]

MATRIX = load()
PERIOD = "4ms"


def duties(**md):
    u = np.zeros(len(INPUT_NAMES))
    for name, value in md.items():
        u[INPUT_NAMES.index(name)] = value
    return u


def start_emulator(channel, *extra):
    return subprocess.Popen(
        [sys.executable, "-m", "epc_hil", "run", "-i", "socketcan", "-c", channel, "--period", PERIOD,
         "--status-every", "1", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


class Ecu:
    """This test's end of vcan0: commands out at their cycle time, frames in."""

    def __init__(self, channel):
        self.channel = channel
        self.bus = can.Bus(interface="socketcan", channel=channel)
        self.codec = EcuCodec(MATRIX)
        self.t0 = time.monotonic()
        self.names: list[str] = []

    def now(self):
        return time.monotonic() - self.t0

    def drive(self, seconds, u=None, send=()):
        """Send ``u`` every command cycle (nothing if None) and ``send`` once, for ``seconds``."""
        for frame in send:
            self.bus.send(frame)
        end, next_send = self.now() + seconds, self.now()
        while (t := self.now()) < end:
            if u is not None and t >= next_send:
                for frame in self.codec.command_frames(u, t):
                    self.bus.send(frame)
                next_send += 0.005
            msg = self.bus.recv(timeout=0.002)
            if msg is not None:
                self.codec.receive(msg, self.now())

    def wait_for_status(self, timeout=60.0):
        """Until the emulator's first status frame: it has started and is on the bus."""
        end = self.now() + timeout
        while "run_state" not in self.codec.status:
            assert self.now() < end, "no status frame from the emulator"
            self.drive(0.05)

    def reopen(self):
        """A socket that saw its interface go down reports it once more: start afresh."""
        self.bus.shutdown()
        self.bus = can.Bus(interface="socketcan", channel=self.channel)

    def close(self):
        self.bus.shutdown()


@pytest.fixture(scope="module")
def emulator_and_ecu(tmp_path_factory):
    """One emulator process for the module (two would answer on the same identifiers), logging
    to a BLF that the last test reads after stopping it."""
    channel, log = "vcan0", tmp_path_factory.mktemp("vcan") / "run.blf"
    proc = start_emulator(channel, "--log", str(log))
    ecu = Ecu(channel)
    try:
        ecu.wait_for_status()
        yield proc, ecu, log
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        finally:
            proc.kill()
            ecu.close()


def test_open_load_valves_raise_the_pressure_frame_and_exhaust_valves_lower_it(emulator_and_ecu):
    _, ecu, _ = emulator_and_ecu
    ecu.drive(0.1, duties())
    p_rest = ecu.codec.value("p_ch")
    assert p_rest == pytest.approx(1e5, rel=0.05)
    ecu.drive(0.3, duties(md_sl=1.0, md_bl=1.0))
    p_loaded = ecu.codec.value("p_ch")
    assert p_loaded > p_rest + 1.5e5
    ecu.drive(0.5, duties(md_se=1.0, md_be=1.0))
    assert ecu.codec.value("p_ch") < p_loaded - 1.0e5
    assert ecu.codec.status["run_state"] == "Running" and ecu.codec.status["cmd_timed_out"] == 0


def test_a_wrong_crc_over_vcan0_is_counted_in_the_diag_frame(emulator_and_ecu):
    _, ecu, _ = emulator_and_ecu
    ecu.drive(0.2, duties())
    before = ecu.codec.status["protection_errors"]
    (bad,) = ecu.codec.command_frames(duties(md_sl=1.0), ecu.now())
    bad.data[0] ^= 0xFF
    ecu.drive(0.5, duties(), send=[bad])
    assert ecu.codec.status["protection_errors"] > before


def test_the_command_timeout_switches_the_valves_off_over_vcan0(emulator_and_ecu):
    _, ecu, _ = emulator_and_ecu
    ecu.drive(0.3, duties(md_sl=0.6))
    assert ecu.codec.value("u_term_sl") > 10.0
    timeouts = ecu.codec.status["cmd_timeouts"]
    ecu.drive(0.5)  # silence
    assert ecu.codec.status["cmd_timed_out"] == 1
    assert ecu.codec.status["cmd_timeouts"] == timeouts + 1
    assert ecu.codec.value("u_term_sl") < 1.0 and ecu.codec.value("i_sl") < 0.05


def _link(state):
    subprocess.run(["ip", "link", "set", "vcan0", state], check=True)


def test_the_emulator_outlives_vcan0_going_down_and_comes_back_with_it(emulator_and_ecu):
    proc, ecu, _ = emulator_and_ecu
    ecu.drive(0.2, duties())
    _link("down")
    try:
        time.sleep(1.5)  # the emulator's sends fail: it reports the bus lost and retries
        assert proc.poll() is None
    finally:
        _link("up")
    ecu.reopen()
    ecu.codec.status.clear()
    ecu.wait_for_status(timeout=30)  # reconnected: its status frames come again
    ecu.drive(0.3, duties(md_sl=0.5))
    assert ecu.codec.value("u_term_sl") > 5.0


def test_sigterm_leaves_a_complete_blf_of_both_directions(emulator_and_ecu):
    proc, ecu, log = emulator_and_ecu
    ecu.drive(0.3, duties(md_sl=0.5))
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)
    summary = proc.stdout.read()
    assert proc.returncode == 0 and "stopped: SIGTERM" in summary
    frames = list(can.LogReader(log))
    sent = sum(int(n) for n in re.findall(r"\w+ (\d+)", next(  # the matrix's and J1939's
        line for line in summary.splitlines() if line.startswith("frames out"))))
    received = sum(int(n) for n in re.findall(r"(\d+)", next(
        line for line in summary.splitlines() if line.startswith("frames in"))))
    assert sum(not m.is_rx for m in frames) == sent > 100
    assert sum(m.is_rx for m in frames) == received > 100
    bus = next(line for line in summary.splitlines() if line.startswith("bus "))
    assert re.search(r"disconnects [1-9]", bus) and re.search(r"reconnects [1-9]", bus)
