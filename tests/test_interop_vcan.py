"""Interoperability on a real SocketCAN vcan0 with no project code on the ECU's side.

Debian's ``cansend`` plays the ECU with valve command frames whose alive counter and CRC this
test computes itself, from the DBC's comment alone: AUTOSAR E2E profile 1, data ID mode both
(CRC-8 SAE J1850 chained as E2E_P01Protect does, over the data ID's low and high byte, then
bytes 1..7), counter 0..14. ``candump -L`` records what the emulator answers, and the
``cantools decode`` command turns that log into physical values, which must be right.
Each cansend is a process of its own, slow inside User-Mode Linux: the emulator is given a
mapping whose command timeout is long enough for that, and the timing asked is loose.
"""

import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from j1850 import crc8_j1850, p01_crc

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "dbc" / "epc.dbc"
VALVE_CMD_ID = 0x0CFF1003  # priority 3, PGN 0xFF10, source address 0x03 (the TCU)
VALVE_CMD_DATA_ID = 0xFF10
CHAMBER_ID = 0x0CFF208C  # priority 3, PGN 0xFF20, source address 0x8C (the actuator)
CHAMBER_DATA_ID = 0xFF20
DUTY_PER_BIT = 0.025  # % per bit of MD_SL .. MD_BE


def valve_command(counter: int, sl=0.0, bl=0.0, se=0.0, be=0.0) -> str:
    """A cansend frame ``ID#DATA``: duties in %, 12 bits each from bit 16, Intel order."""
    raw = [round(md / DUTY_PER_BIT) for md in (sl, bl, se, be)]
    bits = (counter % 15) << 8
    for k, r in enumerate(raw):
        bits |= r << (16 + 12 * k)
    payload = bytearray(bits.to_bytes(8, "little"))
    payload[0] = p01_crc(VALVE_CMD_DATA_ID, bytes(payload))
    return f"{VALVE_CMD_ID:08X}#{payload.hex().upper()}"


def test_own_crc_matches_the_catalogue_and_the_profile_1_example():
    assert crc8_j1850(b"123456789") == 0x4B  # the catalogued check value of CRC-8/SAE-J1850
    assert p01_crc(0x123, bytes(8)) == 0xCC  # the E2E Protocol Specification's profile 1 example


@pytest.fixture
def tools():
    missing = [t for t in ("cansend", "candump") if shutil.which(t) is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} not found: install Debian's can-utils", pytrace=False)


@pytest.fixture
def slow_timeout_mapping(tmp_path):
    mapping = (ROOT / "dbc" / "epc_mapping.toml").read_text()
    patched = re.sub(r"(?m)^command_timeout = [0-9.]+", "command_timeout = 1.0", mapping)
    assert patched != mapping
    path = tmp_path / "mapping.toml"
    path.write_text(patched)
    return path


def _drive(channel: str, seconds: float, counter: int, **duties) -> int:
    """cansend the command every 20 ms or as fast as processes start; the next counter."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        subprocess.run(["cansend", channel, valve_command(counter, **duties)], check=True, timeout=10)
        counter = (counter + 1) % 15
        time.sleep(0.02)
    return counter


def _decoded(log: str) -> list[tuple[float, str, dict[str, float]]]:
    """``cantools decode`` over a candump -L log: (time, message, {signal: value})."""
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC)],
                         input=log, capture_output=True, text=True, check=True, timeout=120).stdout
    frames = []
    for line in out.splitlines():
        m = re.match(r"\((\d+\.\d+)\)\s+\S+\s+\S+\s+::\s+(\w+)\((.*)\)$", line)
        if m:
            values = dict(re.findall(r"(\w+): (-?[\d.]+)", m.group(3)))
            frames.append((float(m.group(1)), m.group(2), {k: float(v) for k, v in values.items()}))
    return frames


@pytest.mark.vcan
@pytest.mark.slow
def test_cansend_commands_move_the_piston_and_candump_frames_decode_to_physical_values(
        vcan_channel, tools, slow_timeout_mapping, tmp_path):
    dump_file = tmp_path / "candump.log"
    emulator = subprocess.Popen(
        [sys.executable, "-m", "epc_hil", "run", "-i", "socketcan", "-c", vcan_channel, "--period",
         "4ms", "--mapping", str(slow_timeout_mapping), "--status-every", "10"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    marks = {}
    try:
        # Up once its first chamber frame is on the bus (starting Python is slow inside UML).
        subprocess.run(["candump", "-n", "1", f"{vcan_channel},{CHAMBER_ID:08X}:1FFFFFFF"],
                       stdout=subprocess.DEVNULL, check=True, timeout=120)
        # Into a file, not a pipe nobody reads while the test drives (64 kB would block candump);
        # it ends by itself 2 s after the emulator falls silent, so the file is complete.
        with dump_file.open("w") as out:
            dump = subprocess.Popen(["candump", "-L", "-T", "2000", vcan_channel], stdout=out)
        counter = _drive(vcan_channel, 2.0, 0)  # all closed: at rest, engaged
        marks["load"] = time.time()
        counter = _drive(vcan_channel, 2.0, counter, sl=100.0, bl=100.0)
        marks["exhaust"] = time.time()
        counter = _drive(vcan_channel, 2.0, counter, se=100.0, be=100.0)
        marks["end"] = time.time()
    finally:
        emulator.terminate()
        emulator.wait(timeout=30)
    dump.wait(timeout=60)
    log = dump_file.read_text()
    frames = _decoded(log)

    def last(message, before):
        values = [v for t, name, v in frames if name == message and t < before]
        assert values, f"no {message} frame decoded before the {before} mark"
        return values[-1]

    chamber = re.findall(rf"(?m)^\(\S+\) \S+ {CHAMBER_ID:08X}#([0-9A-F]{{16}})$", log)
    assert len(chamber) > 100
    for data in map(bytes.fromhex, chamber):  # the emulator's own protection, checked by ours
        assert data[0] == p01_crc(CHAMBER_DATA_ID, data), data.hex()
    counters = [data[1] & 0xF for data in map(bytes.fromhex, chamber)]
    assert max(counters) == 14 and all((b - a) % 15 == 1 for a, b in zip(counters, counters[1:]))
    commands = [v for _, name, v in frames if name == "EPC_ValveCmd"]
    assert commands and max(c["MD_BL"] for c in commands) == 100.0  # cantools reads our frames too
    rest, loaded, vented = (last("EPC_Chamber", marks[k]) for k in ("load", "exhaust", "end"))
    assert rest["P_CH"] == pytest.approx(1.0, abs=0.02) and rest["X_PST"] < 0.1
    assert loaded["X_PST"] > 15.0 and loaded["P_CH"] > 5.0  # disengaged against the disc spring
    assert vented["X_PST"] < 0.5 and vented["P_CH"] < 1.3  # engaged again, chamber vented
    currents = last("EPC_Currents", marks["exhaust"])
    assert currents["I_SL"] == pytest.approx(24 / (11.3 + 0.071), rel=0.02)  # U_sup / (R + r_DS)
    assert currents["I_BL"] == pytest.approx(24 / (9.1 + 0.071), rel=0.02)
    assert currents["I_SE"] == currents["I_BE"] == 0.0
    diag = last("EPC_Diag", marks["end"])
    assert diag["ProtectionErrors"] == 0 and diag["CmdTimeoutCount"] == 0  # our counter and CRC held
    supply = last("EPC_Supply", marks["end"])
    assert supply["U_SUP"] == pytest.approx(24.0, abs=0.01)
    assert supply["P_SUP"] == pytest.approx(9.5, abs=0.01)
