"""What a run leaves behind: every frame on the bus, and optionally a CSV trace of the plant.

Frames go through python-can's writers, chosen by the file's suffix (``.blf``, ``.asc``,
``.log``, ...), so that CANalyzer, SavvyCAN or ``python -m can.player`` read the file.

Both are written under a temporary name beside the target (``epc_hil.files.Output``) and
renamed over it when closed: a run that could not start, or was killed, leaves an earlier file
as it was. A write that fails (a full disk) raises a ``ConfigError`` naming the file, which
ends the run; the partial file is then removed and the earlier one kept.
"""

import copy
import csv
from pathlib import Path

import can
import numpy as np

from epc_hil.errors import ConfigError
from epc_hil.files import Output
from epc_hil.plant.state import DIST_NAMES, DIST_UNITS, INPUT_NAMES, STATE_NAMES, STATE_UNITS


def log_suffix(path) -> str:
    """The suffix that picks the frame log's writer (``.asc`` of ``run.asc.gz``)."""
    suffixes = [s.lower() for s in Path(path).suffixes]
    return suffixes[-2] if len(suffixes) >= 2 and suffixes[-1] == ".gz" else (suffixes[-1] if suffixes else "")


def check_log_format(path) -> None:
    """Refuse, before anything opens, a frame log python-can has no writer for."""
    from can.io.logger import MESSAGE_WRITERS

    suffix = log_suffix(path)
    if suffix not in MESSAGE_WRITERS:
        raise ConfigError(f"--log {path}: python-can writes no {suffix or 'suffix-less'} log "
                          f"(it writes {', '.join(sorted(MESSAGE_WRITERS))})")


class _Sink:
    """An ``Output`` whose write errors end the run in one line and leave the old file."""

    def __init__(self, path, option: str):
        self.path = Path(path)
        self.output = Output(self.path, option)
        self.failed = False

    def failure(self, exc: OSError) -> ConfigError:
        self.failed = True
        return self.output.fail(exc)

    def finish(self, close) -> None:
        """Close with ``close()``; commit the file if every write went through."""
        try:
            close()
        except OSError as exc:
            self.failed = True
            raise self.output.fail(exc) from None
        finally:
            if self.failed:
                self.output.discard()
        if not self.failed:
            self.output.commit()


class FrameLog(_Sink):
    """Frames received and sent, with the time stamps the loop gives them."""

    def __init__(self, path: str | Path):
        check_log_format(path)
        super().__init__(path, "--log")
        try:
            self._writer = can.Logger(self.output.temp)
        except (ValueError, NotImplementedError, ImportError) as exc:
            self.output.discard()
            raise ConfigError(f"--log {self.path}: cannot log frames to this file: {exc}") from None
        except OSError as exc:
            self.output.discard()
            raise self.output.fail(exc) from None
        self.frames = 0

    def write(self, msg: can.Message, timestamp: float, is_rx: bool) -> None:
        if self.failed:
            return  # the run is ending on the write error already raised
        entry = copy.copy(msg)
        entry.timestamp, entry.is_rx = timestamp, is_rx
        try:
            self._writer.on_message_received(entry)
        except OSError as exc:
            raise self.failure(exc) from None
        self.frames += 1

    def event(self, text: str, timestamp: float) -> None:
        """A text marker among the frames (a scenario's fault event), where the format has
        them: ASC and BLF do, the plain .log format does not."""
        log_event = getattr(self._writer, "log_event", None)
        if log_event is not None:
            try:
                log_event(text, timestamp)
            except OSError as exc:
                raise self.failure(exc) from None

    def close(self) -> None:
        if self._writer is not None:
            writer, self._writer = self._writer, None
            self.finish(writer.stop)


class PlantTrace(_Sink):
    """Time, states, duties and disturbances as CSV rows, one every ``interval`` s of simulated time."""

    def __init__(self, path: str | Path, interval: float, option: str = "--trace"):
        super().__init__(path, option)
        self.interval = interval
        try:
            self._file = open(self.output.temp, "w", newline="")
            self._csv = csv.writer(self._file)
            names = ("t",) + STATE_NAMES + INPUT_NAMES + DIST_NAMES
            units = ("s",) + STATE_UNITS + ("1",) * len(INPUT_NAMES) + DIST_UNITS
            self._csv.writerow(f"{n} [{u}]" for n, u in zip(names, units))
        except OSError as exc:
            self.output.discard()
            raise self.output.fail(exc) from None
        self._next = 0.0

    def sample(self, t: float, x: np.ndarray, u: np.ndarray, d: np.ndarray) -> None:
        # t is a whole number of periods up to rounding.
        if t + 1e-9 < self._next:
            return
        try:
            self._csv.writerow([repr(float(v)) for v in (t, *x, *u, *d)])
        except OSError as exc:
            raise self.failure(exc) from None
        self._next += self.interval * max(1, int((t - self._next) // self.interval) + 1)

    def close(self) -> None:
        if self._file is not None:
            file, self._file = self._file, None
            self.finish(file.close)
