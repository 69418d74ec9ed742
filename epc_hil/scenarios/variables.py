"""The variables a condition may name, and the sample of a run they are read from.

- ``t``: simulated time (s);
- the states (``STATE_NAMES``: ``p_ch``, ``x_pst``, ``i_sl`` ...), the duties the plant applies
  (``md_sl`` ...), and the disturbances as applied (``U_sup``, ``p_sup``, ``T_amb`` ...);
- the other signals of the plant (``u_term_sl``, ``r_bl``, ``T_ch`` ...);
- ``sensed.NAME`` for every signal as the ECU is told it, after the sensor faults;
- ``dm1.SPN.FMI``: 1 while the emulator's last DM1 holds that DTC, else 0, and ``dm1.count``,
  its number of DTCs (runs through the period loop only: offline runs send no DM1).
"""

import operator
import re
from dataclasses import dataclass

import numpy as np

from epc_hil.j1939.dtc import MAX_SPN, Dtc
from epc_hil.plant.state import DIST_NAMES, INPUT_NAMES, SIGNAL_NAMES, STATE_NAMES

SENSED = "sensed."


@dataclass
class Sample:
    """One instant of a run, as the scenario engine sees it (SI units, the vector orders of
    ``epc_hil.plant.state``)."""

    t: float
    x: np.ndarray
    u: np.ndarray
    d: np.ndarray
    signals: np.ndarray
    sensed: np.ndarray
    dm1: frozenset = frozenset()  # the DTCs (epc_hil.j1939.dtc.Dtc) of the emulator's last DM1


def _table() -> dict[str, tuple[str, int]]:
    table = {"t": ("t", -1)}
    table.update({n: ("x", i) for i, n in enumerate(STATE_NAMES)})
    table.update({n: ("u", i) for i, n in enumerate(INPUT_NAMES)})
    table.update({n: ("d", i) for i, n in enumerate(DIST_NAMES)})
    for i, n in enumerate(SIGNAL_NAMES):
        table.setdefault(n, ("signals", i))
        table[SENSED + n] = ("sensed", i)
    return table


VARIABLES = _table()


_DM1 = re.compile(r"dm1\.(\d+)\.(\d+)$")


def resolve(name: str):
    """A reader of variable ``name`` from a ``Sample``; KeyError if there is no such variable.
    The readers of the vectors' elements and of ``t`` carry their ``code`` (``_inline``)."""
    if name == "dm1.count":
        return lambda s: float(len(s.dm1))
    if m := _DM1.match(name):
        dtc = Dtc(int(m.group(1)), int(m.group(2)))
        if not 0 < dtc.spn <= MAX_SPN or dtc.fmi > 31:
            raise KeyError(name)
        return lambda s: float(dtc in s.dm1)
    vector, i = VARIABLES[name]
    if vector == "t":
        return _inline(lambda s: s.t, "s.t")
    array = operator.attrgetter(vector)
    # item() makes no numpy scalar on the way: half the time of float(array[i]), the same value
    return _inline(lambda s: float(array(s).item(i)), f"float(s.{vector}.item({i}))")


def _inline(read, code: str):
    """``read`` with ``code``, the same read as an expression of the sample ``s``, which a
    compiled condition writes in place of a call of ``read`` (the call cost more than the read)."""
    read.code = code
    return read
