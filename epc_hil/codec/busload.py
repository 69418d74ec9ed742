"""Worst-case bus load of a CAN matrix at its cycle times.

A classical data frame of n bytes puts at most 8n + g + 13 + floor((g + 8n - 1) / 4) bits on
the wire, interframe space included, with g = 34 control bits for 11-bit and 54 for 29-bit
identifiers, stuffing at its worst (Davis, Burns, Bril & Lukkien, Real-Time Systems 35, 2007).
An 8-byte extended frame is 160 bits: 320 us at 500 kbit/s.
"""

from dataclasses import dataclass
from pathlib import Path

import cantools

from epc_hil.codec.database import DEFAULT_DBC
from epc_hil.errors import ConfigError
from epc_hil.j1939.node import DM1_MIN_GAP
from epc_hil.j1939.transport import BAM_SPACING


def frame_bits(length: int, extended: bool) -> int:
    """Worst-case bits of one classical CAN data frame of ``length`` bytes."""
    if not 0 <= length <= 8:
        raise ConfigError(f"a classical CAN frame carries 0..8 bytes, not {length}")
    g = 54 if extended else 34
    return 8 * length + g + 13 + (g + 8 * length - 1) // 4


@dataclass(frozen=True)
class BusLoad:
    bitrate: int  # bit/s
    per_message: dict[str, float]  # share of the bus, 0..1
    intervals: dict[str, float]  # s between two frames assumed for each message

    @property
    def total(self) -> float:
        return sum(self.per_message.values())


def j1939_intervals(bam_spacing: float = BAM_SPACING) -> dict[str, float]:
    """The least time between two 8-byte frames of the actuator's own J1939 traffic, at its
    worst (epc_hil.j1939): DM1 changing as often as it may (single frames ``DM1_MIN_GAP``
    apart), and at the same time BAM sessions following each other, whose frames keep the
    BAM spacing between sessions too. The one-off address claim is left out; answers to
    requests go at the requester's rate and are its load."""
    return {"DM1 (single frame, on every change)": DM1_MIN_GAP,
            "DM1 (TP.BAM, sessions back to back)": bam_spacing}


def bus_load(dbc_path: str | Path | None = None, bitrate: int | None = None, j1939: bool = True) -> BusLoad:
    """Worst-case load of every message at its GenMsgCycleTime; a message sent on event counts
    at its GenMsgDelayTime (the least time between two of its frames); with ``j1939``, the
    actuator's J1939 traffic (``j1939_intervals``) too. Bitrate: the DBC's ``Baudrate``
    attribute unless given."""
    path = Path(dbc_path or DEFAULT_DBC)
    db = cantools.database.load_file(str(path))
    attributes = db.dbc.attributes if db.dbc else {}
    if bitrate is None:
        if "Baudrate" not in attributes:
            raise ConfigError(f"{path}: no Baudrate attribute; give the bitrate")
        bitrate = int(attributes["Baudrate"].value)
    per_message, intervals = {}, {}
    for m in db.messages:
        delay = m.dbc.attributes.get("GenMsgDelayTime") if m.dbc else None
        interval_ms = m.cycle_time or (delay.value if delay is not None else 0)
        if not interval_ms:
            raise ConfigError(f"{path}: message {m.name} has neither GenMsgCycleTime nor GenMsgDelayTime")
        intervals[m.name] = interval_ms / 1000.0
        per_message[m.name] = frame_bits(m.length, m.is_extended_frame) / intervals[m.name] / bitrate
    for name, interval in (j1939_intervals() if j1939 else {}).items():
        intervals[name] = interval
        per_message[name] = frame_bits(8, extended=True) / interval / bitrate
    return BusLoad(bitrate, per_message, intervals)
