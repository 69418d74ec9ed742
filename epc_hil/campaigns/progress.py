"""A progress bar on stderr: redrawn in place on a terminal, a line every tenth otherwise."""

import sys
import time


class Progress:
    def __init__(self, total: int, stream=None, width: int = 30):
        self.total, self.width = total, width
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.done = self.failed = 0
        self.start = time.monotonic()
        self._shown_tenth = -1

    def __call__(self, result) -> None:
        self.done += 1
        self.failed += not result.passed
        tenth = 10 * self.done // max(1, self.total)
        if self.tty or tenth != self._shown_tenth or self.done == self.total:
            self._shown_tenth = tenth
            self._draw()

    def _draw(self) -> None:
        filled = self.width * self.done // max(1, self.total)
        elapsed = time.monotonic() - self.start
        eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
        text = (f"[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} runs, "
                f"{self.failed} not passed, {elapsed:.0f} s, {eta:.0f} s to go")
        self.stream.write(f"\r{text}\033[K" if self.tty else text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.done:
            self.stream.write("\n")
            self.stream.flush()
