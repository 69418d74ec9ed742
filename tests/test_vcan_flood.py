"""Floods on a real SocketCAN vcan0 (inside User-Mode Linux): the fail-safe holds, the frames
the kernel drops are counted, and no frame ends a run."""

import re
import subprocess
import sys
import time

import can
import pytest

from epc_hil.codec import EcuCodec
from epc_hil.codec.database import DEFAULT_COMMAND_TIMEOUT, DEFAULT_DBC, DEFAULT_MAPPING
from epc_hil.runtime.bus import BusLink
from epc_hil.runtime.flood import cangen_flood

pytestmark = [pytest.mark.vcan, pytest.mark.slow]

PERIOD = 0.004
VOLTAGES_CYCLE = 0.010  # the figure is read from EPC_Voltages, sent every 10 ms


def test_under_a_cangen_flood_the_valves_switch_off_soon_after_the_ecu_goes_silent(vcan_channel):
    r = cangen_flood(vcan_channel, period=f"{PERIOD * 1e3:g}ms")
    assert r["off_after_s"] is not None, "the valves never switched off"
    print(f"\nvalves off {r['off_after_s'] * 1e3:.1f} ms after the last command (u_term_sl "
          f"{r['u_term_sl_while_commanded']:.1f} V while commanded); emulator summary:\n{r['summary']}")
    # Whether the valves were on while the ECU sent depends on how much of the flood the loop
    # reads in time (under UML on a busy machine often too little: then it is off, as it must).
    assert re.search(r"unknown_id [1-9]", r["summary"])  # the flood reached the emulator
    # Under UML a period of work takes far longer than the period: the bound is the timeout,
    # the longest period as it ran, the voltage frame's cycle and a period for its way out.
    longest = int(re.search(r"^execution .* max (\d+) us", r["summary"], re.M).group(1)) * 1e-6
    assert r["off_after_s"] <= DEFAULT_COMMAND_TIMEOUT + longest + VOLTAGES_CYCLE + 2 * PERIOD


def test_frames_the_kernel_drops_are_counted_from_the_socket(vcan_channel):
    link = BusLink(lambda: can.Bus(interface="socketcan", channel=vcan_channel), lambda t, text: None)
    sender = can.Bus(interface="socketcan", channel=vcan_channel)
    try:
        for k in range(5000):  # far beyond the socket's receive buffer, none read meanwhile
            sender.send(can.Message(arbitration_id=0x123, data=k.to_bytes(4, "little"), is_extended_id=False))
        time.sleep(0.2)
        read = 0
        while frames := link.drain(1.0):
            read += len(frames)
        link.close()
        assert 0 < read < 5000
        assert link.counts["rx_queue_overflow"] == 5000 - read
        assert link.lost == 5000 - read
    finally:
        sender.shutdown()


def clamping_matrix(tmp_path):
    dbc, mapping = tmp_path / "m.dbc", tmp_path / "m.toml"
    dbc.write_text(DEFAULT_DBC.read_text().replace("16|12@1+ (0.025,0) [0|100]", "16|12@1+ (0.025,0) [0|0]"))
    mapping.write_text(DEFAULT_MAPPING.read_text())
    return dbc, mapping


def test_a_matrix_a_frame_could_end_a_run_with_is_refused_and_with_clamp_the_frame_is_counted(vcan_channel, tmp_path):
    dbc, mapping = clamping_matrix(tmp_path)
    run = [sys.executable, "-m", "epc_hil", "run", "-i", "socketcan", "-c", vcan_channel, "--period", "4ms",
           "--dbc", str(dbc), "--mapping", str(mapping)]
    refused = subprocess.run([*run, "--duration", "1s"], capture_output=True, text=True, timeout=120)
    assert refused.returncode != 0
    assert "EPC_ValveCmd.MD_SL decodes to 0..102.375 %" in refused.stderr
    assert "Traceback" not in refused.stderr
    mapping.write_text(DEFAULT_MAPPING.read_text().replace('signal = "MD_SL", unit = "%", scale = 100.0',
                                                           'signal = "MD_SL", unit = "%", scale = 100.0, clamp = true'))
    proc = subprocess.Popen([*run, "--status-every", "1000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ecu = EcuCodec()
    bus = can.Bus(interface="socketcan", channel=vcan_channel)
    try:
        end = time.monotonic() + 60
        while "run_state" not in ecu.status:
            assert time.monotonic() < end, "no status frame from the emulator"
            msg = bus.recv(timeout=0.1)
            if msg is not None:
                ecu.receive(msg, 0.0)
        subprocess.run(["cansend", vcan_channel, "0CFF1003#7D00FF0F00000000"], check=True, timeout=10)
        time.sleep(0.5)
        assert proc.poll() is None, "the frame ended the run"
    finally:
        bus.shutdown()
        proc.terminate()
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "clamped 1" in out
