"""Every frame on the bus and every verdict of three closed-loop runs, pinned by a digest.

The closed-loop path (bus, codec, ECU, scenario engine) is made fast by hand; what it computes
must stay byte for byte as it was. A change that means to alter the frames or the verdicts (a
new field, another controller) re-pins them with ``python tests/test_closed_loop_digest.py``
and says so in its commit message.
"""

import hashlib
import json
import sys

import can

from epc_hil.emulator import Emulator
from epc_hil.paths import SCENARIOS_DIR
from epc_hil.scenarios.format import load_scenario
from epc_hil.scenarios.report import to_json

RUNS = ("nominal/gear-shift", "bus-disturbed-tolerated", "pressure-sensor-fails")
PINNED = {
    "nominal/gear-shift": {"frames": 1262, "bus": "ad1fdb5767ecb8dc788995225bf3eeac91b75803faf141c55d2ae17ee1ad8eef",
        "verdicts": "4cbf7ffede5f374a839df9fcb5012185b5699bf40eb880b4b553b89f220ac560"},
    "bus-disturbed-tolerated": {"frames": 845, "bus": "59d29394bc68854d289f19b3a27077d3db3849357f15c937013087ee58261126",
        "verdicts": "bdc8fdb5eee4bac2c92e93a0226a1f5954544c79d11ce8f2af82d4171cca7f61"},
    "pressure-sensor-fails": {"frames": 632, "bus": "7d678ee7c050d4c76572c99835a08ce71746e0c2664e7d8be08b85d2c9aab491",
        "verdicts": "364dac20819db2ea136c3816f8c7db2e51e5e70a9b87bc66b2bb89eec13c3cbc"},
}


def digest(name: str) -> dict:
    """The number of frames, a digest of them in bus order (both ways), and one of the verdicts."""
    frames, n = hashlib.sha256(), 0
    with Emulator(None, scenario=load_scenario(SCENARIOS_DIR / f"{name}.toml")) as emulator:
        tap = can.Bus(interface="virtual", channel=emulator.channel)  # sees what both ends send

        def record(_=None):
            nonlocal n
            while (m := tap.recv(timeout=0)) is not None:
                n += 1
                frames.update(f"{m.arbitration_id:08x} {m.is_extended_id:d} {m.is_fd:d} {m.dlc} "
                              f"{bytes(m.data).hex()}\n".encode())

        outcome = emulator.run_scenario(each_period=record)
        record()
        tap.shutdown()
    report = to_json(outcome)
    verdicts = json.dumps({k: report[k] for k in ("t_end", "error", "events", "expectations")}, sort_keys=True)
    return {"frames": n, "bus": frames.hexdigest(), "verdicts": hashlib.sha256(verdicts.encode()).hexdigest()}


def test_the_frames_and_verdicts_of_closed_loop_runs_are_as_pinned():
    assert {name: digest(name) for name in RUNS} == PINNED


if __name__ == "__main__":
    json.dump({name: digest(name) for name in RUNS}, sys.stdout, indent=4)
    print()
