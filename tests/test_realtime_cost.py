"""Constant cost: an advance allocates nothing, in Python or in the compiled kernel."""

import json
import os
import subprocess
import sys
import tracemalloc

import numpy as np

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
