"""The mapping's J1939 network management: ``[j1939.name.NODE]``, ``[j1939.address_range]`` and
``dtc_table``, checked before anything opens a bus.

A DBC node with a ``[j1939.name.NODE]`` table is a J1939 node: it claims its address of
``[j1939.addresses]`` at start and answers requests. Every field of the NAME may be given; the
others keep ``Name``'s documented defaults. ``dtc_table`` (a path relative to the mapping;
default ``dbc/epc_dtc.toml``) is the actuator's table of which fault raises which DTC.
"""

from collections.abc import Callable
from dataclasses import fields
from pathlib import Path

from epc_hil.errors import ConfigError
from epc_hil.j1939.dtc import DtcTable, load_dtc_table
from epc_hil.j1939.name import Name
from epc_hil.j1939.node import NodeConfig
from epc_hil.paths import DBC_DIR

DEFAULT_DTC_TABLE = DBC_DIR / "epc_dtc.toml"

KEYS = {"name", "address_range", "dtc_table"}
_NAME_FIELDS = tuple(f.name for f in fields(Name))


def node_configs(j1939: dict, addresses: dict[str, int], actuator: str | None, mapping_path: Path,
                 fail: Callable[[str, str], ConfigError]) -> dict[str, NodeConfig]:
    """The NodeConfig of every node that has a NAME; ``actuator`` (the sender of the sensor
    frames) gets the DTC table."""
    names = _table(j1939, "name", fail)
    ranges = _table(j1939, "address_range", fail)
    for node in ranges:
        if node not in names:
            raise fail(f"[j1939.address_range] {node}", "only a node with a [j1939.name] table claims an address")
    table = DtcTable()
    if "dtc_table" in j1939:
        path = j1939["dtc_table"]
        if not isinstance(path, str) or not path:
            raise fail("[j1939] dtc_table", f"must be the path of a DTC table, not {path!r}")
        if actuator not in names:
            raise fail("[j1939] dtc_table", f"the actuator {actuator!r} needs a [j1939.name.{actuator}] table to send DM1")
        table = load_dtc_table(mapping_path.parent / path)
    elif actuator in names:
        table = load_dtc_table(DEFAULT_DTC_TABLE)
    configs = {}
    for node, entry in names.items():
        where = f"[j1939.name.{node}]"
        if node not in addresses:
            raise fail(where, f"node {node} has no address in [j1939.addresses] to claim")
        if not isinstance(entry, dict):
            raise fail(where, "must be a table of NAME fields")
        for key, value in entry.items():
            if key not in _NAME_FIELDS:
                raise fail(f"{where} {key}", f"not a NAME field (fields: {', '.join(_NAME_FIELDS)})")
            try:
                Name(**{key: value})
            except ValueError as exc:
                raise fail(f"{where} {key}", str(exc)) from None
        name = Name(**entry)
        lo, hi = _range(ranges.get(node, [128, 247]), f"[j1939.address_range] {node}", fail)
        diagnoses = node == actuator
        configs[node] = NodeConfig(name, addresses[node], (lo, hi), table if diagnoses else DtcTable(), diagnoses)
    return configs


def _table(j1939: dict, key: str, fail) -> dict:
    value = j1939.get(key, {})
    if not isinstance(value, dict):
        raise fail(f"[j1939.{key}]", "must be a table by DBC node")
    return value


def _range(value, where: str, fail) -> tuple[int, int]:
    ok = (isinstance(value, list) and len(value) == 2
          and all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 253 for v in value)
          and value[0] <= value[1])
    if not ok:
        raise fail(where, f"must be [first, last], addresses 0..253 with first <= last, not {value!r}")
    return value[0], value[1]

