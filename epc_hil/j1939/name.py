"""The J1939-81 NAME: 64 bits that identify a controller application and rank it in contention.

Fields, least significant first (J1939-81, 4.1.1): identity number 21 bits, manufacturer code
11, ECU instance 3, function instance 5, function 8, one reserved bit, vehicle system 7,
vehicle system instance 4, industry group 3, arbitrary address capable 1. On the bus the NAME
travels as 8 bytes, least significant byte first; the numerically smaller NAME wins an address.
"""

from dataclasses import astuple, dataclass, fields

# (field, bits), least significant first; the reserved bit sits between function and vehicle system.
LAYOUT = (
    ("identity_number", 21),
    ("manufacturer_code", 11),
    ("ecu_instance", 3),
    ("function_instance", 5),
    ("function", 8),
    ("reserved", 1),
    ("vehicle_system", 7),
    ("vehicle_system_instance", 4),
    ("industry_group", 3),
    ("arbitrary_address_capable", 1),
)
WIDTH = dict(LAYOUT)


@dataclass(frozen=True)
class Name:
    """A NAME by its fields; ``value`` is the 64-bit number, ``data`` its 8 bytes on the bus.

    The defaults are the actuator's (docs/can.md, "Network management"): a clutch/converter
    control (function 49) on an on-highway vehicle (industry group 1), non-specific vehicle
    system, manufacturer code 0 (none assigned: set your own), identity number 1 (a serial
    number: give each emulator on one bus its own), not arbitrary address capable.
    """

    identity_number: int = 1
    manufacturer_code: int = 0
    ecu_instance: int = 0
    function_instance: int = 0
    function: int = 49
    vehicle_system: int = 0
    vehicle_system_instance: int = 0
    industry_group: int = 1
    arbitrary_address_capable: bool = False

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            limit = (1 << WIDTH[f.name]) - 1
            if f.name == "arbitrary_address_capable":
                if not isinstance(value, bool):
                    raise ValueError(f"{f.name} is true or false, not {value!r}")
            elif isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= limit:
                raise ValueError(f"{f.name} is an integer 0..{limit} ({WIDTH[f.name]} bits), not {value!r}")

    @property
    def value(self) -> int:
        own = dict(zip((f.name for f in fields(self)), astuple(self)), reserved=0)
        number, shift = 0, 0
        for name, bits in LAYOUT:
            number |= int(own[name]) << shift
            shift += bits
        return number

    @property
    def data(self) -> bytes:
        return self.value.to_bytes(8, "little")

    @classmethod
    def from_value(cls, number: int) -> "Name":
        values, shift = {}, 0
        for name, bits in LAYOUT:
            values[name] = (number >> shift) & ((1 << bits) - 1)
            shift += bits
        del values["reserved"]
        values["arbitrary_address_capable"] = bool(values["arbitrary_address_capable"])
        return cls(**values)

    @classmethod
    def from_data(cls, data: bytes) -> "Name":
        return cls.from_value(int.from_bytes(bytes(data[:8]), "little"))
