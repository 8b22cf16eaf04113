"""The command line's progress bar."""

from __future__ import annotations

import sys


class ProgressBar:
    """``progress(done, total)`` drawing one line on a terminal; silent elsewhere (a pipe,
    a log file, a test), so output that is read by programs never holds it."""

    def __init__(self, label: str = "detecting", stream=None, width: int = 30):
        self.stream = sys.stderr if stream is None else stream
        self.label, self.width = label, width
        self.active = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, done: int, total: int) -> None:
        if not self.active or total == 0:
            return
        filled = round(self.width * done / total)
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (self.width - filled)}]"
                          f" {done}/{total}")
        if done == total:
            self.stream.write("\r" + " " * (len(self.label) + self.width + 16) + "\r")
        self.stream.flush()
