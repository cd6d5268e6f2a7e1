"""Atomic file output shared by every writer in the package (models, BVH, pictures, tables).

A file is written to a temporary name in the target's folder, flushed to disk, given the
permissions a new file gets under the current umask, and renamed onto the target, so a reader
never sees a partial file and a failure leaves any existing file untouched.
"""

from __future__ import annotations

import os
import signal
import tempfile
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any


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


class _Terminated(BaseException):
    """SIGTERM (or SIGHUP) arrived while a temporary file existed."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _on_signal(signum: int, frame: object) -> None:
    raise _Terminated(signum)


def _affixes(out: Path) -> tuple[str, str]:
    """The prefix and suffix of :func:`save_atomic`'s temporary files for ``out``."""
    return f".{out.name}.", f".tmp{out.suffix}"


def remove_leftovers(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Remove the temporary files that :func:`save_atomic` for each of ``paths`` left behind
    (a process killed while writing, by SIGKILL or a lost machine, cannot remove its own) and
    return them. Only names of exactly that form are touched, and each folder is listed once;
    call it when no writer of those paths is running.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / ".w.bvh.k3j9x0a1.tmp.bvh").write_text("partial")
    >>> _ = (d / ".w.bvh.notes.txt").write_text("kept")
    >>> [p.name for p in remove_leftovers([d / "w.bvh"])], sorted(p.name for p in d.iterdir())
    (['.w.bvh.k3j9x0a1.tmp.bvh'], ['.w.bvh.notes.txt'])
    """
    by_folder: dict[Path, set[str]] = {}
    for path in paths:
        out = Path(path)
        by_folder.setdefault(out.parent, set()).add(out.name)
    gone = []
    for directory, names in by_folder.items():
        if not directory.is_dir():
            continue
        for p in directory.iterdir():
            target = _leftover_of(p.name)
            if target in names and p.is_file():
                p.unlink(missing_ok=True)
                gone.append(p)
    return gone


def _leftover_of(name: str) -> str | None:
    """The target whose :func:`save_atomic` temporary file ``name`` is (prefix, mkstemp's 8
    random characters without a dot, suffix; see :func:`_affixes`), else ``None``."""
    cut = name.rfind(".tmp")
    if not name.startswith(".") or cut < 10:
        return None
    stem, middle = name[1 : cut - 9], name[cut - 8 : cut]
    if name[cut - 9] != "." or "." in middle:
        return None
    return stem if _affixes(Path(stem)) == (name[: len(stem) + 2], name[cut:]) else None


def save_atomic(write: Callable[[Path], object], path: str | os.PathLike[str]) -> None:
    """Call ``write(tmp_path)`` for a temporary file beside ``path``, then rename it onto
    ``path``; on any failure the temporary file is removed and ``path`` is left as it was.

    An ``OSError`` (a full disk, a directory in the way) is raised again as the same kind of
    error with a message that names ``path``.

    SIGINT (``KeyboardInterrupt``), SIGTERM and SIGHUP during the write remove the temporary
    file too: in the main thread, SIGTERM and SIGHUP are caught for the duration of the call,
    and once the file is gone the signal is delivered again with the handler the process had,
    so the process still ends as the signal asks.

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
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if sig is not None:
                try:
                    previous[sig] = signal.signal(sig, _on_signal)
                except (ValueError, OSError):  # pragma: no cover - not the main interpreter
                    pass
    tmp: str | None = None
    try:
        prefix, suffix = _affixes(out)
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=directory)
        os.close(fd)
        write(Path(tmp))
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, default_mode())
        os.replace(tmp, out)
        tmp = None
    except _Terminated as exc:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        for sig, handler in previous.items():
            if handler is not None:
                signal.signal(sig, handler)
        previous.clear()
        os.kill(os.getpid(), exc.signum)
        raise SystemExit(128 + exc.signum) from None
    except OSError as exc:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        # the same kind of error (errno), naming the target rather than the temporary file
        raise OSError(exc.errno, f"cannot write {out}: {exc.strerror or exc}") from exc
    except BaseException:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        for sig, handler in previous.items():
            if handler is not None:
                signal.signal(sig, handler)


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
