"""Low-level text input shared by the motion readers: safe opening, size cap, decoding, lines.

* Only regular files are read: a FIFO, a device or a socket is refused before it is opened
  (opening a FIFO for reading blocks until a writer appears); a symlink loop, a permission
  problem or any other operating-system error is a :class:`MocapFormatError` naming the file.
* Files larger than :data:`MAX_FILE_BYTES` are refused from their size, before any byte is read
  (``GKPCA_MAX_MOTION_BYTES`` overrides the cap).
* UTF-8 (a leading byte-order mark is accepted and dropped), else Latin-1; NUL bytes are refused.
* Lines end only at LF, CRLF or CR (:func:`split_lines`): vertical tab, form feed, the
  information separators, NEL and U+2028/U+2029 are not line breaks, so line numbers in error
  messages are those of an editor.
"""

from __future__ import annotations

import math
import os
import re
import stat
from pathlib import Path

from .errors import MocapFormatError

__all__ = ["MAX_FILE_BYTES", "MAX_ABS_VALUE", "MIN_FRAME_TIME", "read_text", "split_lines"]

#: Largest motion file read (bytes): 512 MiB, about 50 times the largest CMU clip.
MAX_FILE_BYTES = 512 << 20
#: Largest magnitude accepted for a number in a motion file (offsets in cm or inches, angles
#: in degrees): beyond it, forward kinematics would leave the floating-point range.
MAX_ABS_VALUE = 1e12
#: Shortest frame time accepted (seconds): 1 MHz; shorter ones are corrupt files.
MIN_FRAME_TIME = 1e-6

_LINE_BREAK = re.compile(r"\r\n|\r|\n")


def max_file_bytes() -> int:
    """The size cap: ``GKPCA_MAX_MOTION_BYTES`` when set to an integer, else
    :data:`MAX_FILE_BYTES`.

    Examples
    --------
    >>> max_file_bytes() > 0
    True
    """
    raw = os.environ.get("GKPCA_MAX_MOTION_BYTES", "").strip()
    if raw.isdigit():
        return int(raw)
    return MAX_FILE_BYTES


def read_text(path: str | os.PathLike[str]) -> str:
    """Read a motion file as text (see the module doc), raising :class:`MocapFormatError`.

    Examples
    --------
    >>> import os, tempfile
    >>> p = os.path.join(tempfile.mkdtemp(), "a.bvh")
    >>> _ = open(p, "wb").write(b"\\xef\\xbb\\xbfHIERARCHY\\n")
    >>> read_text(p)
    'HIERARCHY\\n'
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise MocapFormatError(path, None, "file not found") from None
    except OSError as e:
        raise MocapFormatError(path, None, f"cannot open ({e.strerror or e})") from None
    if stat.S_ISDIR(st.st_mode):
        raise MocapFormatError(path, None, "is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise MocapFormatError(path, None, "not a regular file (a FIFO, device or socket)")
    cap = max_file_bytes()
    if st.st_size > cap:
        raise MocapFormatError(
            path,
            None,
            f"file of {st.st_size} bytes exceeds the {cap}-byte limit for motion files "
            "(GKPCA_MAX_MOTION_BYTES raises it)",
        )
    try:
        flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)
        fd = os.open(p, flags)
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise MocapFormatError(path, None, "not a regular file")
            data = fh.read(cap + 1)
    except MocapFormatError:
        raise
    except OSError as e:
        raise MocapFormatError(path, None, f"cannot read ({e.strerror or e})") from None
    if len(data) > cap:
        raise MocapFormatError(path, None, f"file exceeds the {cap}-byte limit for motion files")
    if b"\x00" in data:
        raise MocapFormatError(path, None, "binary data (NUL byte) in a text format")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return text


def split_lines(text: str) -> list[str]:
    """Lines of ``text`` split at LF, CRLF and CR only (``str.splitlines`` also splits at
    ``\\v``, ``\\f``, ``\\x1c``-``\\x1e``, ``\\x85``, U+2028 and U+2029). A leading BOM is
    dropped; like ``splitlines``, a final line break does not start an empty line.

    Examples
    --------
    >>> split_lines("a\\x0bb\\r\\nc\\rd\\n")
    ['a\\x0bb', 'c', 'd']
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    lines = _LINE_BREAK.split(text)
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def check_value(path: str, line: int, value: float, what: str) -> float:
    """``value`` if finite and at most :data:`MAX_ABS_VALUE` in magnitude, else an error at
    ``line``.

    Examples
    --------
    >>> check_value("a.bvh", 3, 12.5, "OFFSET")
    12.5
    """
    if not math.isfinite(value):
        raise MocapFormatError(path, line, f"non-finite value {value!r} for {what}")
    if abs(value) > MAX_ABS_VALUE:
        raise MocapFormatError(
            path, line, f"value {value!r} for {what} exceeds {MAX_ABS_VALUE:g} in magnitude"
        )
    return value


def check_frame_time(path: str, line: int | None, frame_time: float) -> float:
    """A frame time in [:data:`MIN_FRAME_TIME`, 3600] seconds (so the frame rate is finite and
    sane), else an error.

    Examples
    --------
    >>> check_frame_time("a.bvh", 4, 1 / 120) == 1 / 120
    True
    """
    if not (math.isfinite(frame_time) and MIN_FRAME_TIME <= frame_time <= 3600.0):
        raise MocapFormatError(
            path,
            line,
            f"frame time must be positive, between {MIN_FRAME_TIME:g} and 3600 seconds (a "
            f"finite, sane frame rate), got {frame_time!r}",
        )
    return frame_time
