"""``epc-hil demo`` from start to end: real time, three shifts, a fault, a summary and a plot."""

import re
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.wallclock]


def test_demo_shifts_three_times_passes_its_fault_scenario_and_writes_the_plot(tmp_path):
    plot = tmp_path / "out" / "demo.png"
    started = time.monotonic()
    run = subprocess.run([sys.executable, "-m", "epc_hil", "demo", "--plot", str(plot)],
                         capture_output=True, text=True, timeout=120)
    took = time.monotonic() - started
    out = run.stdout
    assert run.returncode == 0, out + run.stderr
    assert took < 60.0
    assert len(re.findall(r"gear shift \d: done in [\d.]+ s", out)) == 3
    assert re.search(r"\[shifts +\d+\.\d+ s\] disengage +x_pst", out)  # live lines while it runs
    assert "FAULT implausible-pressure" in out and "PASSED" in out and "FAIL " not in out
    assert plot.stat().st_size > 20_000 and plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"plot: {plot}" in out


def test_without_the_plot_extra_the_demo_runs_all_the_same_and_says_how_to_get_the_plot(tmp_path):
    """A plain ``pip install`` has no matplotlib: the demo is its first command."""
    plot = tmp_path / "out" / "demo.png"
    no_matplotlib = ("import sys; sys.modules['matplotlib'] = None; from epc_hil.cli import main; "
                     f"sys.exit(main(['demo', '--plot', {str(plot)!r}]))")
    run = subprocess.run([sys.executable, "-c", no_matplotlib], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "no plot: --plot needs matplotlib (pip install 'epc-hil[plot]')" in run.stdout
    assert "PASSED" in run.stdout and not plot.exists()
