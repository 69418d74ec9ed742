"""The pytest plugin as a user meets it: the README's example test, run by pytest in a fresh
process from a directory of its own, finds the fixture through the package's entry point."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).parents[1] / "README.md"
SECTION = "## Testing your own ECU code"


def _example() -> tuple[str, str]:
    """The section's Python block (the test file) and TOML block (its scenario)."""
    text = README.read_text(encoding="utf-8")
    section = text[text.index(SECTION):]
    section = section[:section.index("\n## ", len(SECTION))]
    (python,) = re.findall(r"```python\n(.*?)```", section, re.S)
    (toml,) = re.findall(r"```toml\n(.*?)```", section, re.S)
    return python, toml


@pytest.mark.slow
def test_the_readme_example_passes_with_the_installed_plugin(tmp_path):
    python, toml = _example()
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_my_ecu.py").write_text(python, encoding="utf-8")
    (tmp_path / "tests" / "fill.toml").write_text(toml, encoding="utf-8")
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "3 passed" in run.stdout


@pytest.mark.slow
def test_a_failing_verdict_fails_the_users_test_and_teardown_closes_the_emulator(tmp_path):
    (tmp_path / "never.toml").write_text('name = "n"\ndescription = "d"\nduration = 0.2\n'
                                         '[[expect]]\nname = "never moves"\nnever = "p_ch < 0"\n'
                                         '[[expect]]\nname = "moves"\neventually = "x_pst > 0.01"\nwithin = 0.2\n')
    (tmp_path / "test_fails.py").write_text(
        "import pytest, threading\n"
        "@pytest.mark.epc_emulator(scenario='never.toml')\n"
        "def test_no_ecu_no_movement(epc_emulator):\n"
        "    epc_emulator.wait_until(lambda e: e.t > 0.25, timeout=60)\n"
        "    assert epc_emulator.outcome().passed\n"
        "def test_closed_after(epc_emulator):\n"
        "    assert [t.name for t in threading.enumerate()].count('epc-hil emulator') == 1\n",
        encoding="utf-8")
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_fails.py"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "1 failed, 1 passed" in run.stdout
