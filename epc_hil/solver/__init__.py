"""The plant's solvers, chosen by name or by class (as ``scipy.integrate.solve_ivp`` takes a
method name or an ``OdeSolver`` subclass).

``SOLVERS`` names the steppers that come with the package; each is imported only when asked
for, so that a command pays for the one it uses. Any subclass of ``base.Stepper`` (or class
of its interface) taking ``(params, x0)`` serves as well.
"""

import importlib

# name -> (module, class)
SOLVERS = {
    "realtime": ("epc_hil.solver.realtime", "RealTimeStepper"),
    "reference": ("epc_hil.solver.reference", "ReferenceStepper"),
}


def stepper_class(solver):
    """The ``Stepper`` subclass named by ``solver`` (a key of ``SOLVERS``), or ``solver``
    itself if it is one."""
    from epc_hil.errors import ConfigError

    if isinstance(solver, type):
        return solver  # a Stepper subclass, or any class of its interface
    if solver not in SOLVERS:
        raise ConfigError(f"solver {solver!r}: not one of {', '.join(SOLVERS)}, nor a Stepper subclass")
    module, name = SOLVERS[solver]
    return getattr(importlib.import_module(module), name)


def make_stepper(solver, params, x0):
    """A stepper of ``solver`` (a name or a ``Stepper`` subclass) for ``params`` from ``x0``."""
    return stepper_class(solver)(params, x0)
