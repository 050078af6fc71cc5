"""A signal in the steps between a run's end phases (the terminal status, the result
made after the processing, the held recording's writer forked before the report) is
acted on at the next phase boundary: exit 3, result.json ``aborted`` naming SIGTERM, and
never a record left ``running``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from _signal_probe import SIGNAL_ONCE

ROOT = Path(__file__).resolve().parents[1]

# a SIGTERM to this process on the first call of the patched step (signal_once), then
# the step itself
_PROBE = SIGNAL_ONCE + """
import sys
from bench import live, run_record, session
from bench.cli import main

step, out = sys.argv[1], sys.argv[2]

def signalled(fn):
    def wrapper(*args, **kwargs):
        signal_once()
        return fn(*args, **kwargs)
    return wrapper

owner, name = {"terminal": (session._Run, "_terminal"),
               "result": (run_record.RunRecord, "result"),
               "write_aside": (live.LiveView, "write_aside")}[step]
setattr(owner, name, signalled(getattr(owner, name)))
code = main(["run", "spin-check", "--sim", "-q", "--set", "sim.transport=direct",
             "--out", out])
print(code, bool(hit))
"""


@pytest.mark.parametrize("step", ["terminal", "result", "write_aside"])
def test_a_signal_between_the_end_phases_is_recorded_aborted(tmp_path, step):
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-c", _PROBE, step, str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.stdout.split() == ["3", "True"], (p.stdout, p.stderr[-800:])
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "aborted", res["reason"]
    assert res["reason"].startswith("stopped by SIGTERM"), res["reason"]
    assert (out / "report.md").read_text().startswith("# spin-check: aborted")
