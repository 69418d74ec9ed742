"""Constant cost: an advance allocates nothing, in Python or in the compiled kernel; and the
compiled kernel is never a stale one."""

import json
import os
import shutil
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import epc_hil

from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.params import load_params
from epc_hil.plant.state import D_NOMINAL
from epc_hil.solver.bench import random_duties
from epc_hil.solver.realtime import RealTimeStepper


def test_a_thousand_advances_of_random_commands_leave_python_memory_unchanged():
    s = RealTimeStepper(load_params(), INITIAL_STATES["engaged"])
    u = random_duties(np.random.default_rng(5), 1100, 1e-3)
    d = D_NOMINAL.copy()
    for k in range(100):  # compiled, buffers made
        s.advance(u[k], d, 1e-3)
    tracemalloc.start()
    before, _ = tracemalloc.get_traced_memory()
    for k in range(100, 1100):
        s.advance(u[k], d, 1e-3)
    after, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert after - before < 512  # bytes: no buffer per call


# numba wraps every array it is passed from Python in a small header (freed on return), so
# only a compiled loop over the kernel shows what the kernel itself allocates.
_NRT_PROBE = """
import json
import numba
import numpy as np
from numba.core.runtime import rtsys
from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.params import load_params
from epc_hil.plant.state import D_NOMINAL
from epc_hil.solver import realtime
from epc_hil.solver.bench import random_duties

@numba.njit
def periods(work, u, d):
    for k in range(u.shape[0]):
        realtime._advance(work, u[k], d)

s = realtime.RealTimeStepper(load_params(), INITIAL_STATES["engaged"])
s.advance(np.zeros(4), D_NOMINAL.copy(), 1e-3)
u = random_duties(np.random.default_rng(6), 2000, 1e-3)
d = D_NOMINAL.copy()
periods(s._work, u[:1000], d)
before = rtsys.get_allocation_stats().alloc
periods(s._work, u[1000:], d)
print(json.dumps({"allocations": rtsys.get_allocation_stats().alloc - before}))
"""


def test_the_compiled_kernel_allocates_nothing_over_a_thousand_periods():
    env = {**os.environ, "NUMBA_NRT_STATS": "1"}
    out = subprocess.run([sys.executable, "-c", _NRT_PROBE], env=env, check=True,
                         capture_output=True, text=True, timeout=300).stdout
    assert json.loads(out)["allocations"] == 3  # the loop's own three array arguments, once


_STEADY_CURRENT = """
import numpy as np
from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.params import load_params
from epc_hil.plant.state import D_NOMINAL
from epc_hil.solver.realtime import RealTimeStepper
s = RealTimeStepper(load_params(), INITIAL_STATES["engaged"])
for _ in range(300):
    s.advance(np.array([1.0, 0.0, 0.0, 0.0]), D_NOMINAL.copy(), 1e-3)
print(s.x[0])
"""


@pytest.mark.slow
def test_an_edit_of_the_plant_model_retires_the_cached_kernel(tmp_path):
    package = Path(epc_hil.__file__).parent
    shutil.copytree(package, tmp_path / "epc_hil", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(package.parent / "model", tmp_path / "model")
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def steady_current():
        return float(subprocess.run([sys.executable, "-c", _STEADY_CURRENT], env=env, check=True, cwd=tmp_path,
                                    capture_output=True, text=True, timeout=600).stdout)

    before = steady_current()
    model_py = tmp_path / "epc_hil" / "plant" / "model.py"
    source = model_py.read_text()
    assert "return U_sup * md - r_DS * i" in source
    model_py.write_text(source.replace("return U_sup * md - r_DS * i", "return 0.5 * U_sup * md - r_DS * i"))
    assert steady_current() == pytest.approx(0.5 * before, rel=1e-6)
