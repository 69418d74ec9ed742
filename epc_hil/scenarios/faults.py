"""The fault library: each fault is one small unit acting on a ``FaultContext``.

A fault acts on the model, not only on the frames: through the disturbances ``d``, the live
parameter vector ``p``, the sensed signals, the frames to send and the codec's transmit
settings. The engine rebuilds ``d``, ``p`` and the transmit settings from their fault-free
values and lets the active faults act in the order they were applied (at every boundary
where the result may change: a fault applied or cleared, or while one ``varies``), so that
faults compose (two resistance faults multiply, a voltage ramp starts where an earlier step
left it) and clearing one is simply not applying it any more.

A fault kind is named ``group.kind``; its parameters are declared once (``Param``), which
validates them when a file is loaded and lists them in ``epc-hil scenarios list --faults``.
"""

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from epc_hil.errors import ConfigError
from epc_hil.plant import params as P
from epc_hil.plant.state import (
    D_DOMAIN_HI, D_DOMAIN_LO, P_SUP, SIGNAL_NAMES, T_AMB, T_SUP, U_SUP, VALVES,
)

# Bit of each group in the status frame's active-fault field.
GROUPS = ("valve", "pneumatic", "electric", "mechanic", "sensor", "bus", "temperature")
REQUIRED = object()


class FaultParamError(ConfigError):
    """A fault parameter is missing, unknown or impossible; ``key`` names it."""

    def __init__(self, key: str, why: str):
        self.key = key
        super().__init__(why)


@dataclass
class FaultContext:
    """What faults act on: the disturbances ``d`` and the live parameters ``p`` (indexed as
    ``epc_hil.plant.params`` lays them out; ``p_base`` holds the fault-free values); ``tx``
    maps a message name to the transmit settings the codec applies to it this period (fields
    of ``epc_hil.codec.frames.TxSettings``: ``counter`` normal, freeze or skip;
    ``corrupt_crc``; ``enabled``); ``message_of(frame)`` names a frame's message."""

    d: np.ndarray
    p: np.ndarray
    p_base: np.ndarray
    messages: frozenset[str] = frozenset()
    message_of: Callable[[object], str] = lambda frame: ""
    tx: dict[str, dict] = field(default_factory=dict)
    released: list = field(default_factory=list)  # delayed frames freed when their fault clears


@dataclass(frozen=True)
class Param:
    kind: str  # number, integer, valve, signal, message, choice
    unit: str = ""
    doc: str = ""
    default: object = REQUIRED
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()

    def check(self, key: str, value):
        if self.kind in ("number", "integer"):
            return self._number(key, value)
        allowed = {"valve": VALVES, "signal": SIGNAL_NAMES, "choice": self.choices}.get(self.kind)
        if not isinstance(value, str) or (allowed is not None and value not in allowed):
            raise FaultParamError(key, f"{value!r} is not one of {', '.join(allowed or ('a message name',))}")
        return value

    def _number(self, key, value):
        integral = self.kind == "integer"
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (integral and not isinstance(value, int)):
            raise FaultParamError(key, f"{value!r} is not {'an integer' if integral else 'a number'}")
        if not math.isfinite(value):
            raise FaultParamError(key, f"{value!r} is not finite")
        below = value <= self.lo if self.lo_open else value < self.lo
        above = value >= self.hi if self.hi_open else value > self.hi
        if below or above:
            unit = f" {self.unit}" if self.unit else ""
            raise FaultParamError(key, f"{value!r}{unit} is outside {self._interval()}")
        return value if integral else float(value)

    def _interval(self) -> str:
        lo = f"{'(' if self.lo_open or not math.isfinite(self.lo) else '['}{self.lo:g}"
        hi = f"{self.hi:g}{')' if self.hi_open or not math.isfinite(self.hi) else ']'}"
        return f"{lo}, {hi}"

    def describe(self) -> str:
        unit = f" [{self.unit}]" if self.unit else ""
        limits = f", in {self._interval()}" if math.isfinite(self.lo) or math.isfinite(self.hi) else ""
        default = "" if self.default in (REQUIRED, None) else f", default {self.default!r}"
        return f"{self.doc}{unit}{limits}{default}"


class Fault:
    """One applied fault. Every hook but the ones a fault needs is a no-op, so the engine calls
    them without asking its kind: ``model`` on every active fault, ``sense`` and ``transmit``
    on those that override them (a period copies the signals only for a fault that senses)."""

    group = ""

    def validate(self, ctx: FaultContext) -> None:
        """Checks that need the plant or the DBC; raises FaultParamError."""

    def start(self, ctx: FaultContext, t: float) -> None:
        """Called once when applied, before its first ``model``."""

    def stop(self, ctx: FaultContext) -> None:
        """Called once when cleared."""

    def model(self, ctx: FaultContext, t: float) -> None:
        """Write ``ctx.d``, ``ctx.p`` and ``ctx.tx`` for this period."""

    def varies(self, t: float) -> bool:
        """Whether ``model`` may write other values at a later boundary than at ``t``: the
        engine rebuilds every period only while one active fault says so."""
        return False

    def sense(self, signals: np.ndarray, t: float) -> None:
        """Change the sensed signals in place, in Python floats (an overflow is an inf, which
        the engine diagnoses, not a numpy warning)."""

    def transmit(self, ctx: FaultContext, frames: list, t: float) -> list:
        return frames


def _at(valve: str, field: int) -> int:
    return P.valve_index(VALVES.index(valve), field)


def _ramp(v0: float, v1: float, t0: float, duration: float, t: float) -> float:
    if duration <= 0.0 or t >= t0 + duration:
        return v1
    return v0 + (v1 - v0) * max(t - t0, 0.0) / duration


# ---- valves ----------------------------------------------------------------------------


class StuckValve(Fault):
    """The armature held at a stroke (None: at full stroke) whatever the coil does."""

    group = "valve"

    def __init__(self, valve: str, stroke: float | None):
        self.valve, self.stroke = valve, stroke

    def validate(self, ctx):
        full = ctx.p_base[_at(self.valve, P.X_LIM2)]
        if self.stroke is not None and self.stroke > full:
            raise FaultParamError("stroke", f"{self.stroke!r} m is beyond the full stroke of valve {self.valve} ({full:g} m)")

    def model(self, ctx, t):
        stroke = ctx.p[_at(self.valve, P.X_LIM2)] if self.stroke is None else self.stroke
        ctx.p[_at(self.valve, P.STUCK)] = 1.0
        ctx.p[_at(self.valve, P.X_STUCK)] = stroke


PWS_MODES = {"shorted": P.PWS_SHORTED, "open": P.PWS_OPEN}


class PowerStage(Fault):
    """The driver shorted (the coil always sees the supply) or the circuit open (no current:
    an open coil or an open switch look the same to the plant)."""

    group = "valve"

    def __init__(self, valve: str, mode: str):
        self.valve, self.mode = valve, mode

    def model(self, ctx, t):
        ctx.p[_at(self.valve, P.PWS_MODE)] = PWS_MODES[self.mode]


class ScaleParam(Fault):
    """A plant parameter (entry ``index`` of p) multiplied by a factor."""

    def __init__(self, group: str, index: int, factor: float):
        self.group, self.index, self.factor = group, index, factor

    def model(self, ctx, t):
        ctx.p[self.index] *= self.factor


class SlowValve(Fault):
    """Added armature damping (dirt, wear): the valve opens and closes late."""

    group = "valve"

    def __init__(self, valve: str, added_damping: float):
        self.valve, self.added_damping = valve, added_damping

    def model(self, ctx, t):
        ctx.p[_at(self.valve, P.K)] += self.added_damping


# ---- pneumatics, electrics, temperature: the disturbances --------------------------------


class DisturbanceRamp(Fault):
    """A disturbance stepped (ramp 0) or ramped linearly from its value at onset to ``to``."""

    def __init__(self, group: str, entry: int, to: float, ramp: float):
        self.group, self.entry, self.to, self.ramp = group, entry, to, ramp
        self.t0 = self.v0 = 0.0

    def start(self, ctx, t):
        self.t0, self.v0 = t, float(ctx.d[self.entry])

    def model(self, ctx, t):
        ctx.d[self.entry] = _ramp(self.v0, self.to, self.t0, self.ramp, t)

    def varies(self, t):
        return self.ramp > 0.0 and t < self.t0 + self.ramp  # then _ramp gives ``to`` from t on


class ChamberLeak(Fault):
    """A leak from the chamber to ambient through an orifice of the given diameter; the plant
    takes an effective area, the geometric one times the discharge coefficient."""

    group = "pneumatic"

    def __init__(self, diameter: float, discharge: float):
        self.area = discharge * math.pi * diameter**2 / 4.0

    def model(self, ctx, t):
        ctx.p[P.A_LEAK] += self.area


class BlockedExhaust(Fault):
    """The exhaust port blocked: the exhaust valves open but pass no air."""

    group = "pneumatic"

    def __init__(self, valve: str):
        self.valves = ("se", "be") if valve == "both" else (valve,)

    def model(self, ctx, t):
        for v in self.valves:
            ctx.p[_at(v, P.ALPHA)] = 0.0


# ---- sensors ---------------------------------------------------------------------------


class SensorFault(Fault):
    group = "sensor"

    def __init__(self, signal: str):
        self.i = SIGNAL_NAMES.index(signal)


class SensorStuck(SensorFault):
    """The reading held at ``value``, or at the reading it had when the fault struck."""

    def __init__(self, signal: str, value: float | None):
        super().__init__(signal)
        self.value = value

    def sense(self, signals, t):
        if self.value is None:
            self.value = float(signals[self.i])
        signals[self.i] = self.value


class SensorOffset(SensorFault):
    def __init__(self, signal: str, offset: float):
        super().__init__(signal)
        self.offset = offset

    def sense(self, signals, t):
        signals[self.i] = signals.item(self.i) + self.offset


class SensorGain(SensorFault):
    def __init__(self, signal: str, gain: float):
        super().__init__(signal)
        self.gain = gain

    def sense(self, signals, t):
        signals[self.i] = signals.item(self.i) * self.gain


def _drawn(draw):
    """The numbers of ``draw`` (a seeded generator's method), drawn 64 at a time: numpy fills
    an array draw by draw, so they are the numbers one call each gives, in the same order, for
    a fifth of the cost of a call."""
    while True:
        yield from draw(64).tolist()


class SensorNoise(SensorFault):
    """Gaussian noise, seeded so that a run repeats exactly."""

    def __init__(self, signal: str, std: float, seed: int):
        super().__init__(signal)
        self.std, self.normal = std, _drawn(np.random.default_rng(seed).standard_normal)

    def sense(self, signals, t):
        signals[self.i] = signals.item(self.i) + self.std * next(self.normal)


class SensorDrift(SensorFault):
    """An offset growing at ``rate`` per second from the onset."""

    def __init__(self, signal: str, rate: float):
        super().__init__(signal)
        self.rate, self.t0 = rate, 0.0

    def start(self, ctx, t):
        self.t0 = t

    def sense(self, signals, t):
        signals[self.i] = signals.item(self.i) + self.rate * (t - self.t0)


# ---- bus -------------------------------------------------------------------------------


class BusFault(Fault):
    group = "bus"

    def __init__(self, message: str):
        self.message = message

    def validate(self, ctx):
        if ctx.messages and self.message not in ctx.messages:
            raise FaultParamError("message", f"{self.message!r} is not a message the emulator sends ({', '.join(sorted(ctx.messages))})")

    def _split(self, ctx, frames):
        mine, others = [], []
        for f in frames:
            (mine if ctx.message_of(f) == self.message else others).append(f)
        return mine, others


class DropFrames(BusFault):
    """Drop every ``every``-th frame of a message (1: all of them), or each one with
    probability ``rate`` (seeded) when a rate is given."""

    def __init__(self, message: str, every: int | None, rate: float | None, seed: int):
        super().__init__(message)
        if every is not None and rate is not None:
            raise FaultParamError("rate", "give every (n-th frames) or rate (at random), not both")
        self.every, self.rate, self.count = every or 1, rate, 0
        self.uniform = _drawn(np.random.default_rng(seed).random)

    def _dropped(self) -> bool:
        self.count += 1
        if self.rate is not None:
            return next(self.uniform) < self.rate
        return self.count % self.every == 0

    def transmit(self, ctx, frames, t):
        return [f for f in frames if ctx.message_of(f) != self.message or not self._dropped()]


class DelayFrames(BusFault):
    """Hold each frame of a message back by ``delay``; the ones still held when the fault
    clears go out at once, none is lost."""

    def __init__(self, message: str, delay: float):
        super().__init__(message)
        self.delay, self.held = delay, []

    def transmit(self, ctx, frames, t):
        mine, others = self._split(ctx, frames)
        self.held.extend((t + self.delay, f) for f in mine)
        # Held in the order they came, so in the order they are due (t only grows): the
        # frames due now are the first ones.
        held, n = self.held, 0
        while n < len(held) and held[n][0] <= t + 1e-12:
            n += 1
        if n:
            others.extend(f for _, f in held[:n])
            del held[:n]
        return others

    def stop(self, ctx):
        ctx.released.extend(f for _, f in self.held)
        self.held = []


class TxSetting(BusFault):
    """A transmit setting of the codec for one message: the alive counter frozen or skipping,
    the CRC corrupted, or the message not sent at all."""

    def __init__(self, message: str, setting: str, value):
        super().__init__(message)
        self.setting, self.value = setting, value

    def model(self, ctx, t):
        ctx.tx.setdefault(self.message, {})[self.setting] = self.value


# ---- the registry ----------------------------------------------------------------------


@dataclass(frozen=True)
class FaultKind:
    name: str
    group: str
    doc: str
    params: dict[str, Param]
    build: Callable[..., Fault]

    def make(self, values: dict) -> Fault:
        """A fresh fault from the parameters of a file; FaultParamError names the bad key."""
        unknown = sorted(set(values) - set(self.params))
        if unknown:
            known = ", ".join(self.params) or "none"
            raise FaultParamError(unknown[0], f"unknown parameter of {self.name} (its parameters: {known})")
        args = {}
        for key, param in self.params.items():
            if key in values:
                args[key] = param.check(key, values[key])
            elif param.default is REQUIRED:
                raise FaultParamError(key, f"missing parameter of {self.name}: {param.describe()}")
            else:
                args[key] = param.default
        return self.build(**args)


FAULTS: dict[str, FaultKind] = {}


def _kind(name, doc, params, build):
    FAULTS[name] = FaultKind(name, name.split(".")[0], doc, params, build)


VALVE = Param("valve", doc="valve: " + ", ".join(VALVES))
SIGNAL = Param("signal", doc="signal (see SIGNAL_NAMES)")
MESSAGE = Param("message", doc="DBC message the emulator sends")
RAMP = Param("number", "s", "time to reach the value linearly (0: a step)", 0.0, lo=0.0)
SEED = Param("integer", doc="random seed", default=0, lo=0)

_kind("valve.stuck_closed", "armature held on its seat", {"valve": VALVE},
      lambda valve: StuckValve(valve, 0.0))
_kind("valve.stuck_open", "armature held at full stroke", {"valve": VALVE},
      lambda valve: StuckValve(valve, None))
_kind("valve.stuck_at", "armature held at a stroke",
      {"valve": VALVE, "stroke": Param("number", "m", "stroke", lo=0.0)}, StuckValve)
_kind("valve.coil_open", "coil open circuit: no current flows", {"valve": VALVE},
      lambda valve: PowerStage(valve, "open"))
_kind("valve.power_stage", "power stage shorted (always on) or open (never on)",
      {"valve": VALVE, "mode": Param("choice", doc="shorted or open", choices=("shorted", "open"))}, PowerStage)
_kind("valve.shorted_turns", "shorted coil turns: coil resistance lowered",
      {"valve": VALVE, "resistance_factor": Param("number", "-", "R multiplied by", lo=0.0, hi=1.0, lo_open=True, hi_open=True)},
      lambda valve, resistance_factor: ScaleParam("valve", _at(valve, P.R), resistance_factor))
_kind("valve.slow", "slow valve: added armature damping",
      {"valve": VALVE, "added_damping": Param("number", "N s/m", "damping added to k", lo=0.0, lo_open=True)}, SlowValve)
_kind("valve.clogged", "clogged valve: flow coefficient lowered",
      {"valve": VALVE, "alpha_factor": Param("number", "-", "alpha multiplied by", lo=0.0, hi=1.0, hi_open=True)},
      lambda valve, alpha_factor: ScaleParam("valve", _at(valve, P.ALPHA), alpha_factor))

_kind("pneumatic.supply_pressure", f"supply pressure step or ramp (IC2: {D_DOMAIN_LO[P_SUP]:g} Pa and up)",
      {"to": Param("number", "Pa", "supply pressure (absolute; ambient = loss of supply)", lo=0.0, lo_open=True), "ramp": RAMP},
      lambda to, ramp: DisturbanceRamp("pneumatic", P_SUP, to, ramp))
_kind("pneumatic.chamber_leak", "leak from the chamber to ambient",
      {"diameter": Param("number", "m", "orifice diameter", lo=0.0, hi=0.02, lo_open=True),
       # The valves' flow coefficient of Table 7: the same kind of sharp-edged orifice.
       "discharge": Param("number", "-", "discharge coefficient", 0.6, lo=0.0, hi=1.0, lo_open=True)},
      ChamberLeak)
_kind("pneumatic.blocked_exhaust", "exhaust port blocked",
      {"valve": Param("choice", doc="se, be or both", default="both", choices=("se", "be", "both"))}, BlockedExhaust)

_kind("electric.supply_voltage", f"supply voltage dip or ramp (IC2: {D_DOMAIN_LO[U_SUP]:g} V and up)",
      {"to": Param("number", "V", "supply voltage", lo=0.0), "ramp": RAMP},
      lambda to, ramp: DisturbanceRamp("electric", U_SUP, to, ramp))

_kind("mechanic.load_curve", "changed clutch load curve (worn < 1, stiffer > 1)",
      {"scale": Param("number", "-", "load force multiplied by", lo=0.0, lo_open=True)},
      lambda scale: ScaleParam("mechanic", P.LOAD_SCALE, scale))
_kind("mechanic.friction", "raised piston friction",
      {"factor": Param("number", "-", "friction coefficient mu multiplied by", lo=0.0)},
      lambda factor: ScaleParam("mechanic", P.MU_PST, factor))

for _entry, _name, _where in ((T_SUP, "supply", "supply air"), (T_AMB, "ambient", "ambient")):
    _kind(f"temperature.{_name}",
          f"{_where} temperature (IC2: {D_DOMAIN_LO[_entry]:g} K to {D_DOMAIN_HI[_entry]:g} K)",
          {"to": Param("number", "K", f"{_where} temperature", lo=0.0, lo_open=True), "ramp": RAMP},
          lambda to, ramp, entry=_entry: DisturbanceRamp("temperature", entry, to, ramp))

_kind("sensor.stuck", "reading frozen (at its value when struck, or at value)",
      {"signal": SIGNAL, "value": Param("number", "signal unit", "reading held", default=None)}, SensorStuck)
_kind("sensor.out_of_range", "reading outside its range (a short to supply, a broken wire)",
      {"signal": SIGNAL, "value": Param("number", "signal unit", "reading")}, SensorStuck)
_kind("sensor.short_to_ground", "reading 0", {"signal": SIGNAL}, lambda signal: SensorStuck(signal, 0.0))
_kind("sensor.offset", "reading offset", {"signal": SIGNAL, "offset": Param("number", "signal unit", "added")}, SensorOffset)
_kind("sensor.gain", "reading scaled", {"signal": SIGNAL, "gain": Param("number", "-", "multiplied by")}, SensorGain)
_kind("sensor.noise", "Gaussian noise on the reading",
      {"signal": SIGNAL, "std": Param("number", "signal unit", "standard deviation", lo=0.0), "seed": SEED}, SensorNoise)
_kind("sensor.drift", "reading drifting away",
      {"signal": SIGNAL, "rate": Param("number", "signal unit/s", "drift rate")}, SensorDrift)

_kind("bus.drop", "frames of a message dropped: all, every n-th, or at random",
      {"message": MESSAGE, "every": Param("integer", doc="drop every n-th frame (1, or neither this nor rate: all)", default=None, lo=1),
       "rate": Param("number", "-", "drop probability instead", default=None, lo=0.0, hi=1.0, lo_open=True), "seed": SEED},
      DropFrames)
_kind("bus.delay", "frames of a message delayed",
      {"message": MESSAGE, "delay": Param("number", "s", "delay", lo=0.0, lo_open=True)}, DelayFrames)
_kind("bus.counter", "alive counter frozen or skipping",
      {"message": MESSAGE, "mode": Param("choice", doc="freeze or skip", choices=("freeze", "skip"))},
      lambda message, mode: TxSetting(message, "counter", mode))
_kind("bus.corrupt_crc", "CRC of a message's frames corrupted", {"message": MESSAGE},
      lambda message: TxSetting(message, "corrupt_crc", True))
_kind("bus.stop", "a message no longer sent", {"message": MESSAGE},
      lambda message: TxSetting(message, "enabled", False))

