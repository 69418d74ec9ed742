"""The variables a condition may name, and the sample of a run they are read from.

- ``t``: simulated time (s);
- the states (``STATE_NAMES``: ``p_ch``, ``x_pst``, ``i_sl`` ...), the duties the plant applies
  (``md_sl`` ...), and the disturbances as applied (``U_sup``, ``p_sup``, ``T_amb`` ...);
- the other signals of the plant (``u_term_sl``, ``r_bl``, ``T_ch`` ...);
- ``sensed.NAME`` for every signal as the ECU is told it, after the sensor faults.
"""

from dataclasses import dataclass

import numpy as np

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


def resolve(name: str):
    """A reader of variable ``name`` from a ``Sample``; KeyError if there is no such variable."""
    vector, i = VARIABLES[name]
    if vector == "t":
        return lambda s: s.t
    return lambda s: float(getattr(s, vector)[i])
