"""`epc-hil run` killed by each signal a bench sees: every log it leaves reads back.

SIGINT, SIGTERM and SIGHUP (a lost terminal) end the run cleanly: the frame log and the plant
trace are complete and in place, the earlier files they replace are gone. SIGKILL cannot be
caught: the earlier files are then intact, byte for byte, and the partial ones lie at their
hidden temporary names (``.run~partial-XXXXXXXX.blf``), which a user may inspect or delete.
"""

import csv
import signal
import subprocess
import sys

import can
import pytest

from test_runtime_cli import _stderr_lines, assert_ends_saying_stopped

EARLIER = b"an earlier run\n"

pytestmark = pytest.mark.slow


def start_run(tmp_path, name):
    log, trace = tmp_path / "run.blf", tmp_path / "plant.csv"
    log.write_bytes(EARLIER)
    trace.write_bytes(EARLIER)
    proc = subprocess.Popen(
        [sys.executable, "-m", "epc_hil", "run", "-i", "virtual", "-c", name, "--log", str(log),
         "--trace", str(trace), "--status-every", "0.2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines, seen = _stderr_lines(proc), []
    try:
        # Two live status lines: the run is under way and a BLF chunk may be on disk.
        while sum(line.startswith("t ") for line in seen) < 2:
            seen.append(lines.get(timeout=120))
            assert seen[-1] is not None, "".join(seen[:-1])
    except BaseException:
        proc.kill()
        raise
    return proc, log, trace


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_stop_signal_leaves_complete_logs_that_read_back(tmp_path, stop):
    proc, log, trace = start_run(tmp_path, f"kill-{stop.name}")
    try:
        proc.send_signal(stop)
        proc.wait(timeout=60)
        summary = proc.stdout.read()
    finally:
        proc.kill()
    assert proc.returncode == 0 and f"stopped: {stop.name}" in summary
    frames = list(can.LogReader(log))
    assert len(frames) > 10
    assert_ends_saying_stopped(frames)
    rows = list(csv.reader(trace.open()))
    assert rows[0][0] == "t [s]" and len(rows) > 5
    assert all(len(row) == len(rows[0]) for row in rows)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plant.csv", "run.blf"]


def test_sigkill_leaves_the_earlier_files_intact_and_the_partial_ones_aside(tmp_path):
    proc, log, trace = start_run(tmp_path, "kill-SIGKILL")
    proc.kill()
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert log.read_bytes() == EARLIER and trace.read_bytes() == EARLIER
    partial = sorted(p.name for p in tmp_path.glob(".*~partial-*"))
    assert len(partial) == 2 and partial[0].startswith(".plant~partial-") and partial[0].endswith(".csv")
    assert partial[1].startswith(".run~partial-") and partial[1].endswith(".blf")
    rows = list(csv.reader((tmp_path / partial[0]).open()))
    assert not rows or rows[0][0] == "t [s]"  # what was flushed before the kill, if any, is the trace
