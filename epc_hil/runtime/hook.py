"""What the period loop asks of a fault scenario, and of the other parts it runs.

The loop calls the scenario once per period with the simulated time; the scenario acts only
through the disturbance vector ``d``, the live parameters ``Stepper.p``, the sensor fault
chain on the signal vector, and the bus fault chain on the frames due (or the codec's
per-message settings). With no scenario
the loop runs the plant at its nominal disturbances.
"""

from typing import Protocol

import numpy as np

from epc_hil.solver.base import Stepper


class ScenarioHook(Protocol):
    fault_bits: int
    """The active faults as the status frame's bit field."""

    active_faults: list
    """The active faults as (kind, parameters) pairs: what a J1939 node's DTC table reads."""

    dm1: frozenset
    """Set by the loop each period: the DTCs of the emulator's last DM1."""

    def start(self, stepper: Stepper, codec: object, d: np.ndarray) -> None:
        """Set the starting conditions before the first period: ``stepper.reset``, ``d`` in place,
        and keep ``stepper`` and ``codec`` to act on later."""

    next_step: float
    """The first simulated time at which ``step`` has something to do (-inf: at every boundary);
    the loop calls ``step`` at the boundaries from then on only. Any call of the hook may
    bring it forward (a condition that held, a host trigger, a fault applied)."""

    transmits: bool
    """Whether ``transmit`` may change the frames (bus faults active, frames held back to
    release); while it is False the loop sends the frames as they are, without the call."""

    def step(self, t: float, d: np.ndarray) -> None:
        """Apply what is due at simulated time ``t``: write ``d`` in place, ``stepper.p``,
        the codec's bus fault settings. Nothing else writes ``d`` or ``stepper.p``: the scenario
        may leave them as they are while no fault acts."""

    def sense(self, t: float, signals: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The signals as the sensors report them (the sensor fault chain); ``u`` is the
        command the plant applies over the coming period (the loop's, from the codec)."""

    def transmit(self, t: float, frames: list) -> list:
        """The frames due at ``t`` as the faulty bus carries them: dropped, held back, corrupted;
        frames held back earlier come out here when their delay is over."""

    def trigger(self, t: float, event: int) -> None:
        """A scenario event requested by the test host's control frame."""


class Component:
    """A further part of the period loop, beside the plant's codec: a J1939 network management
    node, a watcher of the run. The loop calls every component at every boundary, in the
    order given; each hook here does nothing, so a component overrides only what it needs."""

    def receive(self, msg, t_bus: float) -> bool:
        """A frame drained at the boundary ``t_bus``, before the codec sees it; True keeps it
        from the codec (a frame addressed to this component)."""
        return False

    def boundary(self, loop, t: float) -> None:
        """The boundary at simulated time ``t``, after the frames were drained and before the
        command is taken: ``loop`` is the ``PeriodLoop`` (its stepper, codec, status)."""

    def frames_due(self, t_bus: float) -> list:
        """Frames to send at this boundary, after the plant's; bus faults act on them too."""
        return []

    def close(self, loop) -> None:
        """The run is over; the bus is still open."""
