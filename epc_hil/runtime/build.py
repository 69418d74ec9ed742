"""Putting an emulator together from what the user names: bus, matrix, plant, scenario, logs."""

import argparse
import importlib
import inspect
import sys
from collections.abc import Callable
from contextlib import contextmanager

import can
import can.cli

from epc_hil.codec import PlantCodec
from epc_hil.codec.database import load
from epc_hil.errors import ConfigError
from epc_hil.plant.cases import INITIAL_STATES
from epc_hil.plant.params import Params, load_params
from epc_hil.runtime.bus import BusLink, Report
from epc_hil.runtime.clock import RealTimeClock, VirtualClock
from epc_hil.runtime.log import FrameLog, PlantTrace, check_log_format
from epc_hil.runtime.loop import Emulator
from epc_hil.solver.base import Stepper

DEFAULT_INITIAL = "engaged"

# Where each stepper lives; imported on demand, so a run pays only for the one it uses.
SOLVERS = {
    "realtime": ("epc_hil.solver.realtime", "RealTimeStepper"),
    "reference": ("epc_hil.solver.reference", "ReferenceStepper"),
}

_NO_BUS = ("no CAN bus configured: give -i/--interface and -c/--channel (e.g. -i socketcan -c vcan0, "
           "or -i virtual), or set them in a python-can configuration file or the CAN_INTERFACE "
           "and CAN_CHANNEL environment variables")


def bus_opener(namespace: argparse.Namespace) -> Callable[[], can.BusABC]:
    """Opens the bus the python-can options (-i/-c/-b, config file, environment) describe."""
    _warn_unnamed_bus_kwargs(namespace)

    def open_bus() -> can.BusABC:
        try:
            return can.cli.create_bus_from_namespace(namespace)
        except argparse.ArgumentError as exc:
            raise exc.__cause__ from None  # python-can's own reason, not its argparse wrapper
    return open_bus


def _warn_unnamed_bus_kwargs(namespace: argparse.Namespace) -> None:
    """Say which ``--bus-kwargs`` the interface names no parameter for: python-can passes them
    on to interfaces that read extra keywords (pcan's FD timing), and drops them silently in
    the others (``virtual``, ``socketcan``), so a misspelt one would go unnoticed."""
    kwargs, interface = getattr(namespace, "bus_kwargs", None) or {}, getattr(namespace, "interface", None)
    if not kwargs or interface not in can.interfaces.BACKENDS:
        return
    module, name = can.interfaces.BACKENDS[interface]
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return  # the bus opener says why it cannot be used
    named = set(inspect.signature(cls.__init__).parameters) | set(inspect.signature(can.BusABC.__init__).parameters)
    for key in sorted(set(kwargs) - named):
        print(f"epc-hil: warning: --bus-kwargs {key}: the {interface} interface names no such "
              "parameter and may ignore it", file=sys.stderr)


@contextmanager
def _bus_configuration():
    """A bus that cannot be opened at the start is the user's configuration: one line."""
    try:
        yield
    except can.CanInterfaceNotImplementedError as exc:
        raise ConfigError(f"{_NO_BUS} ({exc})") from None
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise ConfigError(f"cannot open the CAN bus: {exc}") from None


def open_link(open_bus: Callable[[], can.BusABC], report: Report) -> BusLink:
    """The bus link, reopened by ``open_bus`` after a failure."""
    with _bus_configuration():
        return BusLink(open_bus, report)


def open_bus_once(open_bus: Callable[[], can.BusABC]) -> can.BusABC:
    """The bus itself, for a node that does not reconnect (the reference ECU)."""
    with _bus_configuration():
        return open_bus()


def make_stepper(solver: str, params, x0) -> Stepper:
    module, name = SOLVERS[solver]
    return getattr(importlib.import_module(module), name)(params, x0)


def initial_state(name: str):
    try:
        return INITIAL_STATES[name]
    except KeyError:
        raise ConfigError(f"--initial {name}: no such initial state ({', '.join(INITIAL_STATES)})") from None


def report_to_stderr(t: float, text: str) -> None:
    print(f"[{t:10.3f} s] {text}", file=sys.stderr)


def build_emulator(
    open_bus: Callable[[], can.BusABC],
    *,
    dbc=None,
    mapping=None,
    params=None,
    scenario=None,
    initial: str | None = None,
    solver: str = "realtime",
    period: float = 1e-3,
    clock: str = "realtime",
    log=None,
    trace=None,
    trace_rate: float = 100.0,
    report: Report = report_to_stderr,
) -> Emulator:
    """An emulator ready to ``run``; ``scenario`` is a ``ScenarioHook`` (it sets the start).

    ``params`` is a ``Params``, or a TOML file of entries overriding ``model/table7.toml``.
    Every input is read and the bus opened before the log and the trace are: a start that
    fails leaves no output touched, and closes the bus."""
    codec = PlantCodec(load(dbc, mapping))
    if not isinstance(params, Params):
        params = load_params(overrides=params)
    stepper = make_stepper(solver, params, initial_state(initial or DEFAULT_INITIAL))
    the_clock = RealTimeClock(period) if clock == "realtime" else VirtualClock(period)
    if log:
        check_log_format(log)
    link = open_link(open_bus, report)
    sinks = []
    try:
        emulator = Emulator(link, codec, stepper, the_clock, scenario=scenario)
        if log:
            emulator.frame_log = FrameLog(log)
            sinks.append(emulator.frame_log)
        if trace:
            emulator.trace = PlantTrace(trace, 1.0 / trace_rate)
            sinks.append(emulator.trace)
    except BaseException:
        for sink in sinks:
            sink.output.discard()
        link.close()
        raise
    return emulator
