"""What a run leaves behind: every frame on the bus, and optionally a CSV trace of the plant.

Frames go through python-can's writers, chosen by the file's suffix (``.blf``, ``.asc``,
``.log``, ...), so that CANalyzer, SavvyCAN or ``python -m can.player`` read the file.
"""

import copy
import csv
from pathlib import Path

import can
import numpy as np

from epc_hil.errors import ConfigError
from epc_hil.plant.state import DIST_NAMES, DIST_UNITS, INPUT_NAMES, STATE_NAMES, STATE_UNITS


class FrameLog:
    """Frames received and sent, with the time stamps the loop gives them."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self._writer = can.Logger(self.path)
        except ValueError as exc:
            raise ConfigError(f"{self.path}: cannot log frames to this file: {exc}") from exc
        except OSError as exc:
            raise ConfigError(f"{self.path}: cannot open for writing: {exc.strerror}") from exc
        self.frames = 0

    def write(self, msg: can.Message, timestamp: float, is_rx: bool) -> None:
        entry = copy.copy(msg)
        entry.timestamp, entry.is_rx = timestamp, is_rx
        self._writer.on_message_received(entry)
        self.frames += 1

    def event(self, text: str, timestamp: float) -> None:
        """A text marker among the frames (a scenario's fault event), where the format has
        them: ASC and BLF do, the plain .log format does not."""
        log_event = getattr(self._writer, "log_event", None)
        if log_event is not None:
            log_event(text, timestamp)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.stop()
            self._writer = None


class PlantTrace:
    """Time, states, duties and disturbances as CSV rows, one every ``interval`` s of simulated time."""

    def __init__(self, path: str | Path, interval: float):
        self.path, self.interval = Path(path), interval
        try:
            self._file = open(self.path, "w", newline="")
        except OSError as exc:
            raise ConfigError(f"{self.path}: cannot open for writing: {exc.strerror}") from exc
        self._csv = csv.writer(self._file)
        names = ("t",) + STATE_NAMES + INPUT_NAMES + DIST_NAMES
        units = ("s",) + STATE_UNITS + ("1",) * len(INPUT_NAMES) + DIST_UNITS
        self._csv.writerow(f"{n} [{u}]" for n, u in zip(names, units))
        self._next = 0.0

    def sample(self, t: float, x: np.ndarray, u: np.ndarray, d: np.ndarray) -> None:
        # t is a whole number of periods up to rounding.
        if t + 1e-9 < self._next:
            return
        self._csv.writerow([repr(float(v)) for v in (t, *x, *u, *d)])
        self._next += self.interval * max(1, int((t - self._next) // self.interval) + 1)

    def close(self) -> None:
        self._file.close()
