"""The CAN matrix in memory: a DBC file and a mapping file, checked against each other.

The DBC says where bits are; the mapping (TOML) says which plant variable each signal
carries and how SI units convert to the signal's unit. Both are read once, at start-up, into
the small frozen objects below; any mismatch is a ConfigError naming file, message and signal.
"""

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import cantools

from epc_hil.codec.e2e import DATA_ID_MODES, PROFILES, CheckParams, Custom, CustomCrc, Layout, Protection, Standard
from epc_hil.codec.layout import Field, counts_within
from epc_hil.errors import ConfigError
from epc_hil.files import check_keys, kept_per_version, read_toml
from epc_hil.j1939.config import KEYS as J1939_NM_KEYS
from epc_hil.j1939.config import node_configs
from epc_hil.j1939.node import NodeConfig
from epc_hil.paths import DBC_DIR
from epc_hil.plant.state import INPUT_NAMES, SIGNAL_NAMES

DEFAULT_DBC = DBC_DIR / "epc.dbc"
DEFAULT_MAPPING = DBC_DIR / "epc_mapping.toml"
DEFAULT_COMMAND_TIMEOUT = 0.050  # s
# The fail-safe must act within a second and cannot be shorter than a command cycle: a longer
# one leaves the valves energised too long after an ECU died (50 meant as ms would be 50 s).
COMMAND_TIMEOUT_RANGE = (1e-3, 1.0)  # s
MAX_CYCLE_TIME = 60.0  # s: GenMsgCycleTime of a frame the emulator sends or listens to

# Emulator status a status frame may carry, and what a control frame may ask.
STATUS_NAMES = (
    "sim_time", "run_state", "cmd_timed_out", "rt_factor",
    "overruns", "protection_errors", "cmd_timeouts", "active_faults", "rx_lost",
)
CONTROL_NAMES = ("request", "event_id")

_SECTIONS = {"inputs": INPUT_NAMES, "signals": SIGNAL_NAMES, "status": STATUS_NAMES, "control": CONTROL_NAMES}
_ENTRY_KEYS = {"message", "signal", "unit", "scale", "offset"}
_SECTION_KEYS = {"signals": {"quantum", "noise"}, "inputs": {"clamp"}}  # beyond _ENTRY_KEYS
# The keys of each table; a key not listed is refused, with the file and the key.
_LEGACY_CHECK_KEYS = {"max_delta_counter_init", "max_no_new_or_repeated_data", "sync_counter_init"}
E2E_KEYS = {profile: {"profile", "crc", "counter", *keys} for profile, keys in (  # by profile
    ("P01", {"data_id", "data_id_mode", *_LEGACY_CHECK_KEYS}),
    ("P02", {"data_id_list", *_LEGACY_CHECK_KEYS}),
    ("P05", {"data_id", "max_delta_counter"}),
    ("P11", {"data_id", "data_id_mode", "max_delta_counter"}),
    ("custom", {"data_id", "data_id_mode", "polynomial", "init", "xorout", "counter_max", "max_delta_counter"}),
)}
CODEC_KEYS = {"command_timeout"}
J1939_KEYS = {"match_pgn", "addresses", *J1939_NM_KEYS}
# What the plant accepts of every input: duty cycles in [0, 1] (the paper's IC3; the steppers
# refuse anything else). A command signal must not decode outside it.
INPUT_DOMAIN = (0.0, 1.0)
_COUNTER_RANGE = {"P01": 15, "P02": 16, "P05": 256, "P11": 15}  # counter values of each profile


@dataclass(frozen=True)
class Message:
    """One DBC frame as the codec handles it."""

    name: str
    frame_id: int  # as the DBC gives it; the sender's mapped J1939 address is applied on send
    is_extended: bool
    length: int
    cycle_time: float | None  # s; None for frames sent on event
    phase: float  # s, GenMsgStartDelayTime: first frame at phase, then every cycle_time
    sender: str | None
    fields: tuple[Field, ...]  # every signal of the frame, mapped or not
    e2e: Protection | None
    is_fd: bool = False  # a CAN FD frame; a classical frame with its identifier is another frame

    @property
    def pgn(self) -> int | None:
        return j1939_pgn(self.frame_id)[0] if self.is_extended else None


@dataclass(frozen=True)
class Binding:
    """A plant variable carried by one signal: raw = si * gain + bias."""

    name: str
    message: str
    field: Field
    gain: float
    bias: float
    quantum: float  # SI step of the sensor, 0 for none
    noise: float  # SI standard deviation, 0 for none
    # Raw counts a received value is clamped into: the field's DBC range, cut down for a
    # command to the counts inside INPUT_DOMAIN; and the SI range a command must end up in.
    raw_lo: int
    raw_hi: int
    si_lo: float = -math.inf
    si_hi: float = math.inf


@dataclass(frozen=True)
class Matrix:
    """The DBC and the mapping together: everything the codec of either side needs."""

    messages: dict[str, Message]
    inputs: tuple[Binding, ...]  # INPUT_NAMES order, all present
    signals: tuple[Binding, ...]
    status: tuple[Binding, ...]
    control: tuple[Binding, ...]
    choices: dict[str, dict[int, str]]  # value tables of status and control signals, by name
    command_timeout: float
    match_pgn: bool
    addresses: dict[str, int]  # J1939 source address of each DBC node that has one
    j1939: dict[str, NodeConfig]  # the J1939 nodes (a NAME of [j1939.name]) by DBC node
    dbc_path: Path
    mapping_path: Path

    def messages_of(self, *groups: tuple[Binding, ...]) -> tuple[Message, ...]:
        """The messages carrying the bindings of ``groups``, in DBC order."""
        names = {b.message for group in groups for b in group}
        return tuple(m for m in self.messages.values() if m.name in names)

    def send_id(self, message: Message) -> int:
        """The arbitration id ``message`` goes out with: its sender's mapped source address."""
        address = self.addresses.get(message.sender)
        if address is None or not message.is_extended:
            return message.frame_id
        return (message.frame_id & ~0xFF) | address


def j1939_pgn(can_id: int) -> tuple[int, int | None]:
    """PGN and destination address (None for PDU2, broadcast) of a 29-bit identifier."""
    pgn = (can_id >> 8) & 0x3FFFF
    if (pgn >> 8) & 0xFF < 240:  # PDU1: the PS byte is a destination address
        return pgn & 0x3FF00, pgn & 0xFF
    return pgn, None


def _bits(signal) -> set[int]:
    """The payload bits of a cantools signal, numbered 8 * byte + bit (bit 0 least significant)."""
    if signal.byte_order == "little_endian":
        return set(range(signal.start, signal.start + signal.length))
    bits, at = set(), signal.start  # Motorola: from the MSB down, on to the next byte's bit 7
    for _ in range(signal.length):
        bits.add(at)
        at = at + 15 if at % 8 == 0 else at - 1
    return bits


def _byte_field(signal) -> tuple[int, int, int] | None:
    """(first byte, bit in it, width) of a signal that fills whole bytes little-endian, or lies
    within one byte; None otherwise."""
    bits = sorted(_bits(signal))
    lo = bits[0]
    if bits != list(range(lo, lo + len(bits))):
        return None
    if len(bits) <= 8 and lo // 8 == bits[-1] // 8:
        return lo // 8, lo % 8, len(bits)
    if lo % 8 == 0 and len(bits) % 8 == 0 and (signal.byte_order == "little_endian"):
        return lo // 8, 0, len(bits)
    return None


def load(dbc_path: str | Path | None = None, mapping_path: str | Path | None = None) -> Matrix:
    """Read and check a DBC and its mapping (defaults: ``dbc/epc.dbc``, ``dbc/epc_mapping.toml``)."""
    return _read_matrix(Path(dbc_path or DEFAULT_DBC), Path(mapping_path or DEFAULT_MAPPING))


@kept_per_version(maxsize=8, files=2)
def _read_matrix(dbc_path: Path, mapping_path: Path) -> Matrix:
    """The matrix of a DBC and a mapping, once per version of the two files: laying it out
    costs milliseconds, and every emulator and reference ECU has one. ``Matrix`` is frozen
    and only read from."""
    return _Loader(_read_dbc(dbc_path), dbc_path, read_toml(mapping_path, "mapping file"), mapping_path).matrix()


def _read_dbc(path: Path):
    try:
        return _parse_dbc(path)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such DBC file") from None
    except Exception as exc:  # cantools raises its own parse errors and plain ones alike
        raise ConfigError(f"{path}: not a usable DBC file: {exc}") from None


@kept_per_version(maxsize=8)
def _parse_dbc(path: Path):
    """The DBC as cantools parses it, once per version of the file: parsing it costs tens of
    milliseconds, a tenth of a short closed-loop run. Only read from: ``Matrix`` copies out."""
    return cantools.database.load_file(str(path), database_format="dbc", strict=True)


class _Loader:
    """Walks the mapping once; every complaint names the mapping file and the key."""

    def __init__(self, db, dbc_path: Path, mapping: dict, mapping_path: Path):
        self.db, self.dbc_path, self.mapping, self.path = db, dbc_path, mapping, mapping_path
        self.carried: dict[tuple[str, str], str] = {}  # (message, signal) -> plant variable

    def fail(self, where: str, what: str) -> ConfigError:
        return ConfigError(f"{self.path}: {where}: {what}")

    def table(self, key: str) -> dict:
        value = self.mapping.get(key, {})
        if not isinstance(value, dict):
            raise self.fail(f"[{key}]", "must be a table")
        return value

    def matrix(self) -> Matrix:
        unknown = set(self.mapping) - {"codec", "j1939", "e2e", *_SECTIONS}
        if unknown:
            raise self.fail(f"[{sorted(unknown)[0]}]", f"unknown section (known: codec, j1939, e2e, {', '.join(_SECTIONS)})")
        protections = {name: self.protection(name, entry) for name, entry in self.table("e2e").items()}
        sections = {key: self.section(key) for key in _SECTIONS}
        missing = [n for n in INPUT_NAMES if n not in {b.name for b in sections["inputs"]}]
        if missing:
            raise self.fail("[inputs]", f"plant input {missing[0]} is not mapped (all of {', '.join(INPUT_NAMES)} must be)")
        messages = {}
        for m in self.db.messages:
            fields = tuple(Field.from_signal(s, m.length) for s in m.signals)
            cycle = m.cycle_time / 1000.0 if m.cycle_time else None
            start_delay = m.dbc.attributes.get("GenMsgStartDelayTime") if m.dbc else None
            phase = start_delay.value / 1000.0 if start_delay is not None else 0.0
            sender = m.senders[0] if m.senders else None
            messages[m.name] = Message(m.name, m.frame_id, m.is_extended_frame, m.length, cycle, phase, sender,
                                       fields, protections.get(m.name), bool(m.is_fd))
        matrix = Matrix(
            messages=messages,
            inputs=tuple(sorted(sections["inputs"], key=lambda b: INPUT_NAMES.index(b.name))),
            signals=sections["signals"], status=sections["status"], control=sections["control"],
            choices=self.choices(sections["status"] + sections["control"]),
            command_timeout=self.command_timeout(),
            match_pgn=self.match_pgn(),
            addresses=self.addresses(),
            j1939={},
            dbc_path=self.dbc_path, mapping_path=self.path,
        )
        self.check_directions(matrix)
        return dataclasses.replace(matrix, j1939=self.j1939_nodes(matrix))

    def message(self, where: str, name: str):
        try:
            m = self.db.get_message_by_name(name)
        except KeyError:
            raise self.fail(where, f"message {name!r} is not in {self.dbc_path}") from None
        if m.is_multiplexed() or m.is_container:
            raise self.fail(where, f"message {name!r} is multiplexed or a container, which the codec does not handle")
        return m

    def signal(self, where: str, message, name: str):
        try:
            s = message.get_signal_by_name(name)
        except KeyError:
            raise self.fail(where, f"signal {name!r} is not in message {message.name!r} of {self.dbc_path}") from None
        if s.is_float:
            raise self.fail(where, f"signal {message.name}.{name} is a float signal, which the codec does not handle")
        return s

    def section(self, key: str) -> tuple[Binding, ...]:
        bindings = []
        for name, entry in self.table(key).items():
            where = f"[{key}] {name}"
            if name not in _SECTIONS[key]:
                raise self.fail(where, f"unknown name for [{key}] (known: {', '.join(_SECTIONS[key])})")
            bindings.append(self.binding(where, key, name, entry))
        return tuple(bindings)

    def binding(self, where: str, section: str, name: str, entry) -> Binding:
        if not isinstance(entry, dict) or "message" not in entry or "signal" not in entry:
            raise self.fail(where, "needs { message = ..., signal = ... }")
        allowed = _ENTRY_KEYS | _SECTION_KEYS.get(section, set())
        if extra := set(entry) - allowed:
            raise self.fail(where, f"unknown key {sorted(extra)[0]!r} (allowed: {', '.join(sorted(allowed))})")
        message = self.message(where, entry["message"])
        signal = self.signal(where, message, entry["signal"])
        key = (message.name, signal.name)
        if key in self.carried:
            raise self.fail(where, f"{message.name}.{signal.name} already carries {self.carried[key]}: a signal carries one variable")
        self.carried[key] = name
        if "unit" in entry and entry["unit"] != (signal.unit or ""):
            raise self.fail(where, f"unit {entry['unit']!r} but {message.name}.{signal.name} is in {signal.unit or 'no unit'!r}")
        scale, offset, quantum, noise = (self.number(where, entry, k, d) for k, d in
                                         (("scale", 1.0), ("offset", 0.0), ("quantum", 0.0), ("noise", 0.0)))
        if scale == 0.0:
            raise self.fail(where, "scale must not be 0")
        if quantum < 0.0 or noise < 0.0:
            raise self.fail(where, "quantum and noise must not be negative")
        field = Field.from_signal(signal, message.length)
        gain, bias = scale / field.factor, (offset - field.offset) / field.factor
        if section != "inputs":
            return Binding(name, message.name, field, gain, bias, quantum, noise, field.raw_lo, field.raw_hi)
        raw_lo, raw_hi = self.input_range(where, name, entry, message, field, gain, bias)
        return Binding(name, message.name, field, gain, bias, quantum, noise, raw_lo, raw_hi, *INPUT_DOMAIN)

    def input_range(self, where: str, name: str, entry: dict, message, field: Field, gain: float,
                    bias: float) -> tuple[int, int]:
        """The raw counts a command signal is taken in. Every value its DBC range (the whole
        field when the DBC gives none) decodes to must lie in INPUT_DOMAIN, or the mapping asks
        for ``clamp = true``: then the counts outside it are clamped and counted as ``clamped``
        like those outside the DBC range, instead of reaching the plant."""
        clamp = entry.get("clamp", False)
        if not isinstance(clamp, bool):
            raise self.fail(where, f"clamp must be true or false, not {clamp!r}")
        lo, hi = counts_within(*(si * gain + bias for si in INPUT_DOMAIN))
        inside = max(field.raw_lo, lo), min(field.raw_hi, hi)
        if inside == (field.raw_lo, field.raw_hi) or (clamp and inside[0] <= inside[1]):
            return inside
        dbc = sorted(raw * field.factor + field.offset for raw in (field.raw_lo, field.raw_hi))
        si = sorted((raw - bias) / gain for raw in (field.raw_lo, field.raw_hi))
        decodes = (f"{message.name}.{field.name} decodes to {dbc[0]:g}..{dbc[1]:g} {field.unit}".rstrip()
                   + f" ({si[0]:g}..{si[1]:g} as {name}), outside the plant's "
                   f"[{INPUT_DOMAIN[0]:g}, {INPUT_DOMAIN[1]:g}]")
        if clamp:
            raise self.fail(where, f"{decodes}, and none of its values lies inside")
        raise self.fail(where, f"{decodes}: check scale and offset, give the signal that range in "
                               f"{self.dbc_path}, or set clamp = true to clamp such values and count them")

    def number(self, where: str, entry: dict, key: str, default: float) -> float:
        value = entry.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(where, f"{key} must be a finite number, not {value!r}")
        return float(value)

    def protection(self, name: str, entry) -> Protection:
        where = f"[e2e] {name}"
        if not isinstance(entry, dict) or not {"profile", "counter", "crc"} <= set(entry):
            raise self.fail(where, f"needs {{ profile = ..., counter = ..., crc = ... }} (profiles: {', '.join(PROFILES)})")
        profile = entry["profile"]
        if profile not in PROFILES:
            raise self.fail(f"{where}.profile", f"unknown profile {profile!r} (allowed: {', '.join(PROFILES)})")
        check_keys(entry, E2E_KEYS[profile], f"{self.path}: {where} (profile {profile})")
        message = self.message(where, name)
        crc = self.signal(where, message, entry["crc"])
        counter = self.signal(where, message, entry["counter"])
        wide_crc = profile == "P05"
        crc_at = _byte_field(crc)
        if crc_at is None or crc_at[1] != 0 or crc_at[2] != (16 if wide_crc else 8) or crc.is_signed \
                or (wide_crc and crc.byte_order != "little_endian"):
            shape = "two whole bytes, unsigned, little-endian" if wide_crc else "one whole unsigned byte"
            raise self.fail(f"{where}.crc", f"CRC signal {message.name}.{crc.name} must be {shape}")
        k = crc_at[0]
        if profile == "P02" and k != 0:
            raise self.fail(f"{where}.crc", f"P02 has its CRC in byte 0, not in byte {k} ({message.name}.{crc.name})")
        mode = self.choice(where, entry, profile)
        modulus = self.counter_modulus(where, entry, profile)
        at = _byte_field(counter)
        need = (modulus - 1).bit_length()
        if counter.is_signed or at is None:
            raise self.fail(f"{where}.counter", f"counter signal {message.name}.{counter.name} must be unsigned "
                                                "and within one byte")
        if at[2] < need:
            raise self.fail(f"{where}.counter", f"counter signal {message.name}.{counter.name} has {at[2]} bit(s), "
                                                f"too short for {profile}'s counter 0..{modulus - 1} (needs {need})")
        if profile != "custom":
            header = (k + 2, 0, 8) if profile == "P05" else (k + 1, 0, 4)
            if at != header:
                raise self.fail(f"{where}.counter", f"{profile} has its counter in bits {8 * header[0]}.."
                                                    f"{8 * header[0] + header[2] - 1}; {message.name}.{counter.name} "
                                                    f"is {at[2]} bit(s) from bit {8 * at[0] + at[1]}")
        self.carried[(message.name, counter.name)] = "[e2e] counter"
        self.carried[(message.name, crc.name)] = "[e2e] CRC"
        if mode == "nibble":
            self.nibble_free(where, message, 8 * (k + 1) + 4, {crc.name, counter.name})
        layout = Layout(k, *at)
        legacy = profile in ("P01", "P02")
        if legacy:
            check = CheckParams(
                max_delta=self.count(where, entry, "max_delta_counter_init", 1, 0, 14), legacy=True,
                max_no_new_or_repeated=self.count(where, entry, "max_no_new_or_repeated_data", 14, 0, 14),
                sync_counter=self.count(where, entry, "sync_counter_init", 0, 0, 14))
        else:
            check = CheckParams(max_delta=self.count(where, entry, "max_delta_counter", 2, 1, modulus - 1))
        if profile == "P02":
            return Standard(profile, layout, modulus, check, self.data_id_list(where, entry))
        if mode == "none":
            data_id = 0
        else:
            top = {"low": 0xFF, "nibble": 0x0FFF}.get(mode, 0xFFFF)
            data_id = self.count(where, entry, "data_id", None, 0, top)
        if profile != "custom":
            return Standard(profile, layout, modulus, check, data_id, DATA_ID_MODES.get(profile, {}).get(mode))
        crc_spec = CustomCrc(*(self.count(where, entry, key, None, 0, 0xFF) for key in ("polynomial", "init", "xorout")),
                             data_id_bytes=DATA_ID_MODES["custom"][mode])
        return Custom(profile, layout, modulus, check, data_id, crc_spec)

    def count(self, where: str, entry: dict, key: str, default: int | None, lo: int, hi: int) -> int:
        """An integer key of an [e2e] entry within [lo, hi] (required when ``default`` is None)."""
        if key not in entry and default is not None:
            return default
        value = entry.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            shown = "missing" if value is None else f"not {value!r}"
            raise self.fail(f"{where}.{key}", f"must be an integer 0x{lo:X}..0x{hi:X} ({lo}..{hi}), {shown}")
        return value

    def choice(self, where: str, entry: dict, profile: str) -> str | None:
        modes = DATA_ID_MODES.get(profile)
        if modes is None:
            return None
        if profile == "custom" and "data_id_mode" not in entry:
            raise self.fail(f"{where}.data_id_mode", f"missing (allowed: {', '.join(modes)})")
        mode = entry.get("data_id_mode", "both")
        if mode not in modes:
            raise self.fail(f"{where}.data_id_mode", f"{profile} has no data ID mode {mode!r} (allowed: {', '.join(modes)})")
        if mode == "none" and "data_id" in entry:
            raise self.fail(f"{where}.data_id", "data_id_mode none takes no data_id")
        return mode

    def counter_modulus(self, where: str, entry: dict, profile: str) -> int:
        if profile == "custom":
            return self.count(where, entry, "counter_max", None, 1, 255) + 1
        return _COUNTER_RANGE[profile]

    def data_id_list(self, where: str, entry: dict) -> bytes:
        ids = entry.get("data_id_list")
        if not isinstance(ids, list) or len(ids) != 16 or \
                any(isinstance(i, bool) or not isinstance(i, int) or not 0 <= i <= 0xFF for i in ids):
            raise self.fail(f"{where}.data_id_list", f"must be 16 integers 0..255, one per counter value, not {ids!r}")
        return bytes(ids)

    def nibble_free(self, where: str, message, first_bit: int, own: set[str]) -> None:
        """Data ID mode nibble writes the data ID's high nibble there: no signal may lie in it."""
        nibble = set(range(first_bit, first_bit + 4))
        for s in message.signals:
            if s.name not in own and nibble & _bits(s):
                raise self.fail(f"{where}.data_id_mode", f"nibble mode sends the data ID's high nibble in bits "
                                                         f"{first_bit}..{first_bit + 3}, where {message.name}.{s.name} lies")

    def choices(self, bindings) -> dict[str, dict[int, str]]:
        found = {}
        for b in bindings:
            signal = self.db.get_message_by_name(b.message).get_signal_by_name(b.field.name)
            if signal.choices:
                found[b.name] = {int(k): str(v) for k, v in signal.choices.items()}
        return found

    def command_timeout(self) -> float:
        codec = self.table("codec")
        check_keys(codec, CODEC_KEYS, f"{self.path}: [codec]")
        timeout = self.number("[codec]", codec, "command_timeout", DEFAULT_COMMAND_TIMEOUT)
        lo, hi = COMMAND_TIMEOUT_RANGE
        if not lo <= timeout <= hi:
            raise self.fail("[codec] command_timeout", f"{timeout!r} s is outside {lo:g}..{hi:g} s")
        return timeout

    def match_pgn(self) -> bool:
        match = self.table("j1939").get("match_pgn", False)
        if not isinstance(match, bool):
            raise self.fail("[j1939] match_pgn", f"must be true or false, not {match!r}")
        if match:
            seen = {}
            for m in self.db.messages:
                if m.is_extended_frame:
                    pgn = j1939_pgn(m.frame_id)[0]
                    if pgn in seen:
                        raise self.fail("[j1939] match_pgn", f"messages {seen[pgn]} and {m.name} share PGN 0x{pgn:04X} "
                                                             f"in {self.dbc_path}, so they cannot be told apart by PGN")
                    seen[pgn] = m.name
        return match

    def addresses(self) -> dict[str, int]:
        j1939 = self.table("j1939")
        check_keys(j1939, J1939_KEYS, f"{self.path}: [j1939]")
        addresses = j1939.get("addresses", {})
        if not isinstance(addresses, dict):
            raise self.fail("[j1939.addresses]", "must be a table of node = address")
        nodes = {n.name for n in self.db.nodes}
        for node, address in addresses.items():
            if node not in nodes:
                raise self.fail(f"[j1939.addresses] {node}", f"no node of that name in {self.dbc_path}")
            if isinstance(address, bool) or not isinstance(address, int) or not 0 <= address <= 253:
                raise self.fail(f"[j1939.addresses] {node}", f"a source address is 0..253, not {address!r}")
        return dict(addresses)

    def j1939_nodes(self, matrix: Matrix) -> dict[str, NodeConfig]:
        """The J1939 nodes; the actuator, which sends the sensor frames, diagnoses."""
        actuator = next((m.sender for m in matrix.messages_of(matrix.signals)), None)
        return node_configs(self.table("j1939"), matrix.addresses, actuator, self.path, self.fail)

    def check_directions(self, matrix: Matrix) -> None:
        """A message carries one kind: inputs, control, sensor signals or status."""
        kinds = {}
        for section in ("inputs", "control", "signals", "status"):
            for b in getattr(matrix, section):
                other = kinds.setdefault(b.message, section)
                if other != section:
                    raise self.fail(f"[{section}] {b.name}", f"message {b.message!r} already carries [{other}] entries; "
                                                             "a message carries one kind")
        for m in matrix.messages_of(matrix.inputs, matrix.signals, matrix.status):
            if m.cycle_time is None:
                raise self.fail(m.name, f"message {m.name!r} has no GenMsgCycleTime in {self.dbc_path}")
            if not 0.0 < m.cycle_time <= MAX_CYCLE_TIME or not 0.0 <= m.phase <= MAX_CYCLE_TIME:
                raise self.fail(m.name, f"message {m.name!r} has GenMsgCycleTime {m.cycle_time * 1e3:g} ms and "
                                        f"GenMsgStartDelayTime {m.phase * 1e3:g} ms in {self.dbc_path}: each must "
                                        f"lie in 0..{MAX_CYCLE_TIME * 1e3:g} ms, the cycle above 0")
        slowest = max(m.cycle_time for m in matrix.messages_of(matrix.inputs))
        if matrix.command_timeout < slowest:
            raise self.fail("[codec] command_timeout", f"{matrix.command_timeout!r} s is shorter than the command "
                                                       f"frames' cycle time ({slowest * 1e3:g} ms)")
