"""Helpers of the command-line tests: run ``gkpca`` in-process, read its one error line."""

from __future__ import annotations

from gkpca import cli


def run(capsys, *argv):
    """``gkpca ARGV...`` in this process: (exit code, stdout, stderr)."""
    code = cli.main(list(map(str, argv)))
    out = capsys.readouterr()
    return code, out.out, out.err


def one_error_line(err: str) -> str:
    """The single ``gkpca: error:`` line of ``err`` (asserting there is one and no traceback)."""
    lines = [ln for ln in err.splitlines() if ln.startswith("gkpca: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]
