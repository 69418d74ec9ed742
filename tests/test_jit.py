"""The compile options of ``epc_hil.jit``."""

import importlib

import numba
import numpy as np

from epc_hil import jit


def _total(x):
    return x.sum()


def test_a_kernel_compiles_without_reference_counting():
    assert jit.kernel(_total).targetoptions["_nrt"] is False


def test_a_numba_without_the_option_still_compiles_the_kernels(monkeypatch):
    """``_nrt`` is not documented: a release that drops it must not break the plant."""
    owner = next(c for c in numba.core.cpu.CPUTargetOptions.__mro__ if "_nrt" in vars(c))
    monkeypatch.delattr(owner, "_nrt")
    try:
        total = importlib.reload(jit).kernel(_total)
        assert "_nrt" not in total.targetoptions
        assert total(np.arange(4.0)) == 6.0
    finally:
        monkeypatch.undo()
        importlib.reload(jit)
