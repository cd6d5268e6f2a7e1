"""The progress bar of the command line (``gkpca fit``, ``denoise``, ``demo``) and of
:mod:`gkpca.batch`: below both, so that ``batch`` does not import ``cli`` (``cli`` calls
``batch``, never the other way round)."""

from __future__ import annotations

import sys
import time
from typing import IO


class Progress:
    """A tiny progress bar on a stream (stderr by default).

    On a terminal it redraws one line; otherwise it prints a single summary
    line when closed. Use as a context manager.

    Parameters
    ----------
    total : int
        Number of steps.
    label : str
    stream : file-like, optional
    enabled : bool, optional
        False silences it entirely.

    Examples
    --------
    >>> import io
    >>> buf = io.StringIO()
    >>> with Progress(3, "work", stream=buf) as bar:
    ...     for _ in range(3):
    ...         bar.advance()
    >>> buf.getvalue().startswith("work: 3/3")
    True
    """

    def __init__(
        self, total: int, label: str, stream: IO[str] | None = None, enabled: bool = True
    ) -> None:
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.done = 0
        self.start = time.perf_counter()
        isatty = getattr(self.stream, "isatty", None)
        self.live = bool(enabled and callable(isatty) and isatty())

    def __enter__(self) -> Progress:
        self._draw()
        return self

    def advance(self, n: int = 1) -> None:
        """Record ``n`` more finished steps."""
        self.done = min(self.total, self.done + n)
        self._draw()

    def _draw(self) -> None:
        if not self.live:
            return
        width = 24
        filled = int(width * self.done / self.total)
        bar = "#" * filled + "-" * (width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {self.done}/{self.total}")
        self.stream.flush()

    def __exit__(self, *exc: object) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        prefix = "\r" if self.live else ""
        self.stream.write(f"{prefix}{self.label}: {self.done}/{self.total} in {elapsed:.2f} s\n")
        self.stream.flush()
