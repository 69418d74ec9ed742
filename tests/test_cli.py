import subprocess
import sys

from epc_hil import __version__
from epc_hil.cli import main


def test_version_is_printed(capsys):
    try:
        main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    assert __version__ in capsys.readouterr().out


def test_console_entry_point_runs_help():
    out = subprocess.run(
        [sys.executable, "-m", "epc_hil", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "usage: epc-hil" in out


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "commands" in capsys.readouterr().out


def test_output_cut_short_by_the_reader_is_not_a_traceback():
    # Standard output is a pipe whose reader has gone, as under `epc-hil ... | head`.
    child = "import os, sys; r, w = os.pipe(); os.close(r); os.dup2(w, 1); " \
            "from epc_hil.cli import main; sys.exit(main(['scenarios', 'list']))"
    done = subprocess.run([sys.executable, "-u", "-c", child], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert "Traceback" not in done.stderr and "BrokenPipeError" not in done.stderr
