"""Diagnostic trouble codes (J1939-73): which injected fault raises which DTC, and the DM1/DM2 memory.

The table is data (``dbc/epc_dtc.toml``, docs/can.md): each rule names a fault of the scenario
library, optionally narrows it by the fault's text parameters (``valve = "sl"``) and by a
condition on its numeric ones (``when = "to < 18"``, the scenario condition grammar), and gives
the SPN, FMI and warning lamp of the DTC it raises. Faults no rule names are ones the actuator's
electronics cannot see (a worn clutch, a drifting sensor inside its range) and raise nothing.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

from epc_hil.errors import ConfigError
from epc_hil.files import kept_per_version, read_toml
from epc_hil.scenarios.conditions import Condition, ConditionError, compile_condition
from epc_hil.scenarios.faults import FAULTS, FaultParamError, REQUIRED

# Lamp status byte of DM1/DM2 (J1939-73 5.7.1): two bits each, 01 = on.
LAMPS = {"protect": 0, "amber": 2, "red": 4, "mil": 6}
MAX_SPN = (1 << 19) - 1
MAX_OC = 126  # 127 means "not available"
_RULE_KEYS = {"fault", "when", "spn", "fmi", "lamp", "text"}


@dataclass(frozen=True, order=True)
class Dtc:
    spn: int
    fmi: int

    def __str__(self):
        return f"SPN {self.spn} FMI {self.fmi}"


def encode_dtc(dtc: Dtc, occurrences: int) -> bytes:
    """The 4 bytes of a DTC, conversion method 0 (J1939-73 5.7.1.9)."""
    return bytes([dtc.spn & 0xFF, (dtc.spn >> 8) & 0xFF, ((dtc.spn >> 16) & 0x7) << 5 | dtc.fmi,
                  min(occurrences, MAX_OC) & 0x7F])


def decode_dm(data: bytes) -> tuple[int, list[tuple[Dtc, int]]]:
    """The lamp byte and the (DTC, occurrence count) list of a DM1 or DM2 payload; the all-zero
    DTC J1939-73 sends when there is none is no DTC."""
    dtcs = []
    for k in range(2, len(data) - 3, 4):
        b = data[k:k + 4]
        spn = b[0] | b[1] << 8 | (b[2] >> 5) << 16
        if spn or b[2] & 0x1F:
            dtcs.append((Dtc(spn, b[2] & 0x1F), b[3] & 0x7F))
    return (data[0] if data else 0), dtcs


@dataclass(frozen=True)
class Rule:
    fault: str
    match: dict[str, str]  # text parameters the fault must have
    when: Condition | None  # over its numeric parameters
    dtc: Dtc
    lamp: str
    text: str

    def raised_by(self, kind: str, params: dict) -> bool:
        if kind != self.fault or any(params.get(k) != v for k, v in self.match.items()):
            return False
        return self.when is None or self.when.holds(params)


@dataclass(frozen=True)
class DtcTable:
    rules: tuple[Rule, ...] = ()
    path: Path | None = None

    def raised(self, faults) -> dict[Dtc, str]:
        """The DTCs (with their lamp) that the active ``faults``, (kind, parameters) pairs, raise."""
        found = {}
        for kind, params in faults:
            for rule in self.rules:
                if rule.dtc not in found and rule.raised_by(kind, params):
                    found[rule.dtc] = rule.lamp
        return found


def fault_parameters(kind: str, params: dict) -> dict:
    """A fault's parameters with its declared defaults filled in, as rules read them."""
    declared = FAULTS[kind].params
    return {k: params.get(k, p.default if p.default is not REQUIRED else None) for k, p in declared.items()}


@kept_per_version(maxsize=8)
def load_dtc_table(path: Path) -> DtcTable:
    """Read and check a DTC table; every complaint names the file and the key.

    The table of one version of a file is kept and shared (a table is immutable): every
    network emulator of a campaign or a test session reads the same one, and checking it,
    its conditions compiled, costs about a millisecond."""
    data = read_toml(path, "DTC table")
    if set(data) - {"dtc"} or not isinstance(data.get("dtc", []), list):
        raise ConfigError(f"{path}: a DTC table holds [[dtc]] entries only")
    rules = [_rule(path, f"dtc[{n}]", entry) for n, entry in enumerate(data.get("dtc", []))]
    seen = {}
    for n, rule in enumerate(rules):
        if rule.dtc in seen and rule.lamp != rules[seen[rule.dtc]].lamp:
            raise ConfigError(f"{path}: dtc[{n}].lamp: {rule.dtc} has lamp {rules[seen[rule.dtc]].lamp!r} "
                              f"in dtc[{seen[rule.dtc]}]: one DTC, one lamp")
        seen.setdefault(rule.dtc, n)
    return DtcTable(tuple(rules), path)


def _rule(path: Path, where: str, entry) -> Rule:
    def fail(key, why):
        return ConfigError(f"{path}: {where}{'.' + key if key else ''}: {why}")

    if not isinstance(entry, dict):
        raise fail("", "must be a table")
    kind = FAULTS.get(entry.get("fault"))
    if kind is None:
        raise fail("fault", f"{entry.get('fault')!r} is not a fault of the library (epc-hil scenarios list --faults)")
    texts = {k for k, p in kind.params.items() if p.kind in ("valve", "signal", "choice", "message")}
    numbers = {k for k, p in kind.params.items() if p.kind in ("number", "integer")}
    match = {}
    for key, value in entry.items():
        if key in _RULE_KEYS:
            continue
        if key not in texts:
            raise fail(key, f"not a text parameter of {kind.name} (allowed: {', '.join(sorted(texts | _RULE_KEYS))})")
        try:
            match[key] = kind.params[key].check(key, value)
        except FaultParamError as exc:
            raise fail(key, str(exc)) from None
    when = None
    if "when" in entry:
        def resolve(name):
            if name not in numbers:
                raise KeyError(name)
            return lambda params: _number(params.get(name))
        try:
            when = compile_condition(entry["when"], resolve)
        except ConditionError as exc:
            raise fail("when", f"{entry['when']!r}: {exc} (numeric parameters of {kind.name}: "
                               f"{', '.join(sorted(numbers)) or 'none'})") from None
    spn, fmi = entry.get("spn"), entry.get("fmi")
    if isinstance(spn, bool) or not isinstance(spn, int) or not 0 < spn <= MAX_SPN:
        raise fail("spn", f"an SPN is an integer 1..{MAX_SPN} (19 bits), not {spn!r}")
    if isinstance(fmi, bool) or not isinstance(fmi, int) or not 0 <= fmi <= 31:
        raise fail("fmi", f"an FMI is an integer 0..31, not {fmi!r}")
    lamp = entry.get("lamp", "amber")
    if lamp not in LAMPS:
        raise fail("lamp", f"{lamp!r} is not one of {', '.join(LAMPS)}")
    text = entry.get("text", "")
    if not isinstance(text, str):
        raise fail("text", "must be a string")
    return Rule(kind.name, match, when, Dtc(spn, fmi), lamp, text)


def _number(value) -> float:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


@dataclass
class Memory:
    """The fault memory behind DM1 and DM2: the active DTCs, the previously active ones, and how
    often each became active (its occurrence count)."""

    active: dict[Dtc, str] = field(default_factory=dict)  # DTC -> lamp
    previous: dict[Dtc, str] = field(default_factory=dict)
    occurrences: dict[Dtc, int] = field(default_factory=dict)

    def update(self, raised: dict[Dtc, str]) -> bool:
        """Take the DTCs raised now; True when DM1 changes."""
        if raised.keys() == self.active.keys():
            return False
        for dtc in raised.keys() - self.active.keys():
            self.occurrences[dtc] = self.occurrences.get(dtc, 0) + 1
            self.previous.pop(dtc, None)
        for dtc in self.active.keys() - raised.keys():
            self.previous[dtc] = self.active[dtc]
        self.active = dict(raised)
        return True

    def clear_previous(self) -> None:
        """DM3: the previously active DTCs and their counts are gone."""
        for dtc in self.previous:
            self.occurrences.pop(dtc, None)
        self.previous = {}

    def clear_all(self) -> None:
        """DM11: everything is cleared; a fault still present is detected again at once (count 1)."""
        self.previous = {}
        self.occurrences = dict.fromkeys(self.active, 1)

    def dm1(self) -> bytes:
        return self._payload(self.active)

    def dm2(self) -> bytes:
        return self._payload(self.previous)

    def _payload(self, dtcs: dict[Dtc, str]) -> bytes:
        lamps = 0
        for lamp in set(self.active.values()):
            lamps |= 1 << LAMPS[lamp]
        body = b"".join(encode_dtc(d, self.occurrences.get(d, 1)) for d in sorted(dtcs)) or bytes(4)
        return (bytes([lamps, 0xFF]) + body).ljust(8, b"\xff")
