"""Atomic file output shared by every writer in the package (models, BVH, pictures, tables).

A file is written to a temporary name in the target's folder, flushed to disk, given the
permissions a new file gets under the current umask, and renamed onto the target, so a reader
never sees a partial file and a failure leaves any existing file untouched.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def default_mode() -> int:
    """Permission bits of a new file under the current umask (``mkstemp`` would use 0o600).

    Examples
    --------
    >>> default_mode() & 0o600
    384
    """
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def save_atomic(write: Callable[[Path], object], path: str | os.PathLike[str]) -> None:
    """Call ``write(tmp_path)`` for a temporary file beside ``path``, then rename it onto
    ``path``; on any failure the temporary file is removed and ``path`` is left as it was.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.txt")
    >>> save_atomic(lambda t: t.write_text("hi"), p)
    >>> open(p).read()
    'hi'
    """
    out = Path(path)
    directory = out.parent if str(out.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=f".tmp{out.suffix}", dir=directory)
    os.close(fd)
    try:
        write(Path(tmp))
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, default_mode())
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_atomic(path: str | os.PathLike[str], data: str | bytes) -> None:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` atomically.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.bin")
    >>> write_atomic(p, b"abc"); open(p, "rb").read()
    b'abc'
    """
    raw = data.encode("utf-8") if isinstance(data, str) else data
    save_atomic(lambda t: t.write_bytes(raw), path)
