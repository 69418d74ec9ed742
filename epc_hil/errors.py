"""The errors a user sees as a one-line diagnosis instead of a traceback."""


class EpcHilError(Exception):
    """Base of every error the command line reports as ``epc-hil CMD: error: ...``."""


class ConfigError(EpcHilError, ValueError):
    """A file or value given by the user does not fit; the message names the file and key."""


class SimulationError(EpcHilError):
    """A run cannot go on: the plant left its domain, a solver gave up, or a signal is no
    number. A scenario run ends on it with its verdicts decided at that time."""


class PlantDomainError(SimulationError, ArithmeticError):
    """The plant left its physical domain: the message names the state, its value and the time."""

    def __init__(self, state: str, value: float, t: float, why: str = ""):
        self.state, self.value, self.t = state, value, t
        detail = f": {why}" if why else ""
        super().__init__(f"plant left its physical domain at t = {t:.6f} s: {state} = {value!r}{detail}")


class SignalDomainError(SimulationError, ArithmeticError):
    """A signal to be sent is not a finite number (sensor faults composed to inf or NaN, say)."""

    def __init__(self, signal: str, value: float, t: float, why: str = ""):
        self.signal, self.value, self.t = signal, value, t
        detail = f": {why}" if why else ""
        super().__init__(f"sensed {signal} = {value!r} at t = {t:.6f} s is not a finite number{detail}")
