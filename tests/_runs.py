"""Runs the tests record once and then process again (shared by the replay tests)."""

from __future__ import annotations

from pathlib import Path

import pytest


def wire_spin_check(tmp_path_factory: pytest.TempPathFactory, seed: int) -> tuple[Path, dict]:
    """An in-process simulated spin-check recorded through the wire: (run dir, result)."""
    from bench.session import run_session

    d = tmp_path_factory.mktemp("wire") / "spin"
    code, res = run_session("spin-check", d, sets=["sim.transport=wire"], seed=seed, sim=True,
                            quiet=True)
    assert code == 0, res
    return d, res
