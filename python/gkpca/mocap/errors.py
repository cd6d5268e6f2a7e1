"""Errors raised by the motion-capture readers."""

from __future__ import annotations

import os

__all__ = ["MocapFormatError", "ParseError"]


class MocapFormatError(ValueError):
    """A motion-capture file is malformed or unsupported.

    The message names the file and, where known, the 1-based line number, in
    the usual ``path:line: message`` form.

    Parameters
    ----------
    path : str or os.PathLike
        The offending file.
    line : int or None
        1-based line number, or ``None`` when the problem is not tied to a line.
    message : str
        What is wrong.

    Attributes
    ----------
    path : str
    line : int or None
    reason : str

    Examples
    --------
    >>> err = MocapFormatError("walk.bvh", 12, "expected 3 numbers after OFFSET")
    >>> str(err)
    'walk.bvh:12: expected 3 numbers after OFFSET'
    >>> isinstance(err, ValueError)
    True
    """

    def __init__(self, path: str | os.PathLike[str], line: int | None, message: str) -> None:
        self.path = os.fspath(path)
        self.line = line
        self.reason = message
        where = self.path if line is None else f"{self.path}:{line}"
        super().__init__(f"{where}: {message}")


#: Alias used by the tracker issue; the same class as :class:`MocapFormatError`.
ParseError = MocapFormatError
