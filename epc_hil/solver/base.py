"""The one interface every plant solver offers.

The runtime loop, ``simulate`` and ``validate`` drive any solver through it and never ask
which one they hold (as ``scipy.integrate.solve_ivp`` drives any ``OdeSolver``).
"""

from abc import ABC, abstractmethod

import numpy as np

from epc_hil.plant import model
from epc_hil.plant.params import Params
from epc_hil.plant.state import N_SIGNALS


class Stepper(ABC):
    """Advances the plant state with inputs and disturbances held constant over each call.

    Attributes
    ----------
    t : float
        Simulated time in s.
    x : ndarray, shape (16,)
        The state, in ``epc_hil.plant.state.STATE_NAMES`` order. Read it; do not write it.
    p : ndarray
        The live parameter vector. Faults write into it between calls; the next call uses it.
    params : Params
        The parameter set the stepper was made with (its load curve among them).
    """

    t: float
    x: np.ndarray
    p: np.ndarray
    params: Params

    @abstractmethod
    def advance(self, u: np.ndarray, d: np.ndarray, dt: float) -> None:
        """Advance by ``dt`` seconds with duties ``u`` (4,) and disturbances ``d`` (5,) held.

        Raises ``epc_hil.errors.PlantDomainError`` if the state leaves its physical domain.
        """

    def signals(self, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        """The signal vector (``SIGNAL_NAMES`` order) at the current state."""
        out = np.empty(N_SIGNALS)
        model.signals(self.x, np.asarray(u, float), np.asarray(d, float), self.p,
                      self.params.load_x, self.params.load_F, out)
        return out

    @abstractmethod
    def reset(self, x0: np.ndarray, t0: float = 0.0) -> None:
        """Restart from state ``x0`` at time ``t0``."""
