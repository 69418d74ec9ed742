"""``epc-hil run`` as a user starts it: bus options, logs, summary, and stopping by signal."""

import csv
import queue
import re
import signal
import subprocess
import sys
import threading

import can
import pytest

from epc_hil.cli import main
from epc_hil.codec import EcuCodec
from epc_hil.j1939.node import HOLD_OFF, is_network_frame


def assert_ends_saying_stopped(frames):
    """The log's sent frames end in the status frames once more, sealed in step with the cyclic
    ones and saying ``Stopped``, after ``Running`` all along."""
    ecu, states, names = EcuCodec(), [], []
    for msg in (m for m in frames if not m.is_rx and not is_network_frame(m)):
        assert ecu.receive(msg, 0.0), ecu.receiver.last_outcome
        names.append(ecu.receiver.last_message)
        if names[-1] == "EPC_Status":
            states.append(ecu.status["run_state"])
    assert names[-2:] == ["EPC_Status", "EPC_Diag"]
    assert states[-1] == "Stopped" and set(states[:-1]) == {"Running"}


@pytest.fixture
def no_can_config(monkeypatch, tmp_path):
    """No python-can configuration file or environment variable in reach."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)


def test_run_without_a_bus_says_how_to_configure_one(no_can_config, capsys):
    assert main(["run"]) == 1
    err = capsys.readouterr().err
    assert "epc-hil run: error: no CAN bus configured" in err
    assert "-i/--interface" in err and "Traceback" not in err


def test_a_bus_that_cannot_be_opened_is_an_error_naming_it(no_can_config, capsys):
    assert main(["run", "-i", "socketcan", "-c", "no-such-can9"]) == 1
    assert "epc-hil run: error: cannot open the CAN bus" in capsys.readouterr().err


def test_a_bad_period_is_refused_by_the_option_parser(capsys):
    with pytest.raises(SystemExit):
        main(["run", "-i", "virtual", "--period", "fast"])
    assert "not a duration: 'fast'" in capsys.readouterr().err


def test_a_virtual_clock_run_logs_frames_traces_the_plant_and_prints_the_summary(tmp_path, capsys):
    log, trace = tmp_path / "run.asc", tmp_path / "plant.csv"
    assert main(["run", "-i", "virtual", "-c", "cli-virtual", "--clock", "virtual", "--duration", "200ms",
                 "--log", str(log), "--trace", str(trace), "--trace-rate", "100"]) == 0
    printed = capsys.readouterr()
    assert "<- EPC_ValveCmd" in printed.err and "-> EPC_Chamber" in printed.err
    out = printed.out
    assert re.search(rf"cycles {200 + round(HOLD_OFF / 1e-3)} ", out)  # the address claim's hold-off, then 200
    for line in ("lateness", "execution", "frames out", "protection errors 0", "command timeouts"):
        assert line in out
    frames = list(can.LogReader(log))
    sent = sum(int(n) for n in re.findall(r"\w+ (\d+)", out.split("frames out")[1].split("\n")[0]))
    assert len(frames) == sent > 50
    assert_ends_saying_stopped(frames)
    rows = list(csv.reader(open(trace)))
    assert rows[0][0] == "t [s]" and len(rows) - 1 == 20


def _stderr_lines(proc) -> queue.Queue:
    lines = queue.Queue()

    def pump():
        for line in proc.stderr:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    return lines


@pytest.mark.parametrize("suffix, stop", [(".blf", signal.SIGTERM), (".asc", signal.SIGINT)])
def test_a_stop_signal_closes_a_complete_readable_log_and_prints_the_summary(tmp_path, suffix, stop):
    log = tmp_path / f"run{suffix}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "epc_hil", "run", "-i", "virtual", "-c", "sigterm", "--log", str(log),
         "--status-every", "0.2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines, seen = _stderr_lines(proc), []
    try:
        # the second live status line (0.4 s): past the address claim's 0.25 s hold-off
        while sum(line.startswith("t ") for line in seen) < 2:
            seen.append(lines.get(timeout=120))
            assert seen[-1] is not None, "".join(seen[:-1])
        proc.send_signal(stop)
        proc.wait(timeout=60)
        summary = proc.stdout.read()
    finally:
        proc.kill()
    assert proc.returncode == 0
    assert f"stopped: {stop.name}" in summary
    out = next(line for line in summary.splitlines() if line.startswith("frames out"))
    sent = sum(int(n) for n in re.findall(r"\w+ (\d+)", out))
    frames = list(can.LogReader(log))
    assert len(frames) == sent > 10
    assert all(not m.is_rx for m in frames)
    assert_ends_saying_stopped(frames)


def test_the_bus_may_come_from_python_cans_config_file(no_can_config, tmp_path, capsys):
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = from-canrc\n")
    assert main(["run", "--clock", "virtual", "--duration", "10ms"]) == 0
    assert "epc-hil run on Virtual bus channel from-canrc" in capsys.readouterr().err


def test_the_bus_may_come_from_python_cans_environment_variables(no_can_config, monkeypatch, capsys):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    assert main(["run", "--clock", "virtual", "--duration", "10ms"]) == 0
    assert "epc-hil run on Virtual bus channel from-env" in capsys.readouterr().err
