"""Offline scenario runs: the file's ``[[commands]]`` play the ECU, with no bus at all.

``ScriptedCommands`` stands in the period loop's codec and ``runtime.bus.NullLink`` in its
bus link, so that an offline run goes through the same ``PeriodLoop.step`` as any other: at
the boundary t, the command, the scenario step, the signals of the state at t and the sensor
faults; then the plant advances one period. No frame is ever built or sent, so bus faults are
logged and counted in the fault bits but change nothing here: they act in runs on a bus.
"""

import bisect

import numpy as np

from epc_hil.codec.database import Matrix, load
from epc_hil.codec.plant_side import PlantCodec
from epc_hil.plant.state import N_INPUTS


class ScriptedCommands:
    """The ECU's part in an offline run, in the codec's place: duty steps held until the next
    one (zeros before the first). The messages are those the emulator would send (so that bus
    faults are checked against them); no frame is ever one of them, and the transmit settings
    go nowhere."""

    protection_errors = timeouts = 0

    def __init__(self, steps, sent_messages: frozenset[str]):
        self.times = [at for at, _ in steps]
        self.duties = [u for _, u in steps]
        self.off = np.zeros(N_INPUTS)
        self.sent_messages = sent_messages
        self.counts: dict[str, int] = {}

    def command(self, t: float) -> tuple[np.ndarray, bool]:
        k = bisect.bisect_right(self.times, t + 1e-9)
        return (self.duties[k - 1] if k else self.off), False

    def pop_requests(self) -> list:
        return []

    def frames_due(self, t: float, signals: np.ndarray, status: dict | None = None) -> list:
        return []

    status_frames = frames_due

    def message_of(self, frame) -> str:
        return ""

    def apply_tx(self, settings: dict[str, dict]) -> None:
        pass

    def reset(self) -> None:
        pass


def sent_messages(matrix: Matrix | None = None) -> frozenset[str]:
    """The messages the emulator sends with this CAN matrix: what bus faults may name."""
    return PlantCodec(matrix or load()).sent_messages
