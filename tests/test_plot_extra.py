"""Plots need matplotlib, an optional extra: without it, one clear error naming the option."""

import sys

import pytest

from epc_hil import ConfigError
from epc_hil.ecu.recording import EcuRecording
from epc_hil.files import pyplot

NEEDS = "needs matplotlib (pip install 'epc-hil[plot]')"


@pytest.fixture
def no_matplotlib(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib then raises ImportError


def test_pyplot_names_the_option_that_needs_the_extra(no_matplotlib):
    with pytest.raises(ConfigError, match=r"^--compare-plot needs matplotlib \(pip install 'epc-hil\[plot\]'\)$"):
        pyplot("--compare-plot")


def test_the_demos_plot_says_what_it_needs(no_matplotlib, tmp_path):
    with pytest.raises(ConfigError, match=r"needs matplotlib"):
        EcuRecording().plot(tmp_path / "demo.png")
    assert not (tmp_path / "demo.png").exists()


def test_simulate_refuses_plot_before_it_runs(no_matplotlib, tmp_path, capsys):
    from epc_hil.cli import main

    assert main(["simulate", "--plot", str(tmp_path / "p.png")]) != 0
    assert NEEDS in capsys.readouterr().err
