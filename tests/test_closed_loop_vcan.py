"""The emulator and the reference ECU as two processes on a real SocketCAN vcan0: a gear shift.

Inside User-Mode Linux every system call is slow, so the emulator runs at a 4 ms period, the
ECU's sensor timeout is widened to 200 ms and the times asked are loose; on a host the same
shift takes about 2 s (see tests/test_ecu_closed_loop.py for the tight figures).
"""

import re
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.vcan, pytest.mark.slow]

CHAMBER_ID = 0x0CFF208C  # EPC_Chamber as the actuator sends it
SHIFT_WITHIN = 4.0  # s, for the whole cycle: disengage, hold, engage, vent


def _epc_hil(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "epc_hil", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kw)


def test_reference_ecu_completes_a_gear_shift_against_the_emulator_process(vcan_channel):
    bus = ["-i", "socketcan", "-c", vcan_channel]
    emulator = _epc_hil("run", *bus, "--period", "4ms", "--status-every", "10")
    try:
        # The ECU starts once the emulator runs steadily: its first period loads the compiled
        # plant, a pause the ECU would rightly take for a dead sensor.
        subprocess.run(["candump", "-n", "100", f"{vcan_channel},{CHAMBER_ID:08X}:1FFFFFFF"],
                       stdout=subprocess.DEVNULL, check=True, timeout=120)
        ecu = _epc_hil("ecu", *bus, "--shifts", "1", "--until-done", "--duration", "60s",
                       "--sensor-timeout", "200ms")
        out, _ = ecu.communicate(timeout=120)
    finally:
        emulator.terminate()
        emulator_out, _ = emulator.communicate(timeout=30)
    assert ecu.returncode == 0, out
    phases = re.findall(r"gear shift 1: (\S+)", out)
    assert phases[:5] == ["disengage", "hold", "engage-fast", "engage-slow", "vent"], out
    done = re.search(r"shift 1: done in ([\d.]+) s", out)
    assert done and float(done.group(1)) <= SHIFT_WITHIN, out
    assert "no fault" in out
    assert "protection errors 0" in emulator_out, emulator_out  # every command frame passed E2E
