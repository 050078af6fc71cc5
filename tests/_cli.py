"""What every user error of the CLI looks like (cli.md): one line on stderr, no
traceback, the documented exit code."""

from __future__ import annotations

import subprocess


def one_line_error(p: subprocess.CompletedProcess, *words: str, code: int | None = 2) -> str:
    """The error line of a finished command; asserts its exit code (unless ``code`` is
    None), that it is one line without a traceback, and that it names each of ``words``."""
    err = p.stderr.strip()
    if code is not None:
        assert p.returncode == code, (p.returncode, p.stderr)
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    return err
