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
    "nominal/gear-shift": {"frames": 1262, "bus": "d4bd8cd1cf300a62d8d6b03827fe7cafa1d593b6cce2885582b23fbc23d4ab14",
        "verdicts": "b2987c73b87f6d347d15de2ef971728d905063bdb8675a9bb9a3e0eff0232b1b"},
    "bus-disturbed-tolerated": {"frames": 845, "bus": "3015494c2303aad94a49f3e8e72df33cfd6c887ba119f679d78b0625c6c4f58b",
        "verdicts": "eefbf4be57501031af1ff54ebdb29f9c683f9c23900fc80a47be3725207333ae"},
    "pressure-sensor-fails": {"frames": 632, "bus": "8a8932e6f1d03a6c81c07bea72b4c64e9308b7940b1e822b7efe72517e1a0a38",
        "verdicts": "da158d9965e5717616ccca6c5fc35d9509c5e6ee45946d3638ab1bac7d6c6505"},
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
