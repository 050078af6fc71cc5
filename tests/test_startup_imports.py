"""The commands that run nothing start without numba or scipy (issue 12): checked with
``python -X importtime``, which lists every module the process imported."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("numba", "scipy")


def imported(*args: str) -> set[str]:
    p = subprocess.run([sys.executable, "-X", "importtime", "-m", "bench", *args],
                       capture_output=True, text=True, timeout=120)
    return {line.rsplit("|", 1)[-1].strip() for line in p.stderr.splitlines()
            if line.startswith("import time:")}


@pytest.mark.parametrize("args", [
    ["--help"],
    ["procedures"],
    ["procedures", "--json"],
    ["table", "status", "--port", "socket://127.0.0.1:9", "--timeout", "0.2"],
])
def test_light_commands_import_neither_numba_nor_scipy(args):
    modules = imported(*args)
    assert "bench.cli" in modules  # the listing is real
    assert not [m for m in modules if m.split(".")[0] in HEAVY], args



@pytest.mark.parametrize("args", [["--help"], ["run", "--help"], ["campaign", "--help"]])
def test_help_imports_neither_numpy_nor_the_settings_schema(args):
    modules = imported(*args)
    assert "bench.cli" in modules
    assert not [m for m in modules if m.split(".")[0] in ("numpy", "pydantic")], args
