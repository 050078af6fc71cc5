"""The marker that a procedure's chain is compiled: valid for the kernels' sources as they
are, gone stale when one of them changes (numba compiles again then)."""

from __future__ import annotations

from pathlib import Path

from bench import first_run


def test_the_marker_holds_until_a_kernel_source_changes(tmp_path: Path, monkeypatch) -> None:
    tree = tmp_path / "tree"
    for folder in first_run.KERNEL_SOURCES:
        (tree / folder).mkdir(parents=True)
        (tree / folder / "_loop.py").write_text("x = 1\n")
    monkeypatch.setattr(first_run, "ROOT", tree)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    assert not first_run.chain_compiled("nav-trial")
    first_run.note_compiled("nav-trial")
    assert first_run.marker("nav-trial").parent == tmp_path / "cache"
    assert first_run.chain_compiled("nav-trial")
    assert not first_run.chain_compiled("self-calibration")  # one procedure at a time
    (tree / first_run.KERNEL_SOURCES[0] / "_loop.py").write_text("x = 22\n")
    assert not first_run.chain_compiled("nav-trial")
