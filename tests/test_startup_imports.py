"""The commands that run nothing start without numba or scipy (issue 12): checked with
``python -X importtime``, which lists every module the process imported. And what a bench
process sets up for itself: BLAS on one thread, full garbage collections made rarer."""

from __future__ import annotations

import json
import os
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


def test_procedures_listing_comes_from_its_cache_without_numpy_or_pydantic():
    from bench.commands.procedures import build_listing

    subprocess.run([sys.executable, "-m", "bench", "procedures"], capture_output=True,
                   timeout=120, check=True)  # the cache is current from here on
    probe = ("import json, sys; from bench.cli import _main; code = _main(['procedures', "
             "'--json']); print(json.dumps(sorted(sys.modules)), file=sys.stderr)")
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                       timeout=120, check=True)
    modules = json.loads(p.stderr.splitlines()[-1])
    assert "bench.commands.procedures" in modules
    assert not [m for m in modules if m.split(".")[0] in ("numpy", "pydantic")]
    assert json.loads(p.stdout) == build_listing()


def test_procedures_cache_is_used_only_while_its_files_are_unchanged(tmp_path, monkeypatch):
    from bench.commands import procedures as cmd

    root = tmp_path / "tree"
    (root / "procedures" / "paths").mkdir(parents=True)
    (root / "procedures" / "paths" / "a.toml").write_text("x = 1\n")
    (root / "bench").mkdir()
    (root / "bench" / "mod.py").write_text("A = 1\n")
    monkeypatch.setattr(cmd, "cache_file", lambda: tmp_path / "listing.json")
    monkeypatch.setattr(cmd, "_imported_sources", lambda r: ["bench/mod.py"])
    entries = [{"name": "p", "duration_s": 1.5, "moves": 2, "phases": []}]
    cmd._store(root, entries)
    assert cmd._cached(root) == entries
    (root / "bench" / "mod.py").write_text("A = 2\n")  # a source the build imported
    assert cmd._cached(root) is None
    cmd._store(root, entries)
    assert cmd._cached(root) == entries
    (root / "procedures" / "paths" / "b.toml").write_text("x = 1\n")  # a new path file
    assert cmd._cached(root) is None
    cmd._store(root, entries)
    (root / "procedures" / "paths" / "a.toml").write_text("x = 2\n")
    assert cmd._cached(root) is None


THREADS_PROBE = ("import os, bench, numpy, scipy.linalg; a = numpy.ones((400, 400)); "
                 "a @ a; scipy.linalg.solve(a + 400 * numpy.eye(400), a[0]); "
                 "print(len(os.listdir('/proc/self/task')))")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="counts /proc/self/task")
def test_a_bench_process_runs_its_linear_algebra_on_its_own_thread():
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    p = subprocess.run([sys.executable, "-c", THREADS_PROBE], capture_output=True, text=True,
                       timeout=120, check=True, env=env)
    assert int(p.stdout) == 1  # no BLAS pool spinning beside the runner
    if (os.cpu_count() or 1) >= 2:  # an explicit setting still wins
        p = subprocess.run([sys.executable, "-c", THREADS_PROBE], capture_output=True,
                           text=True, timeout=120, check=True,
                           env=dict(env, OPENBLAS_NUM_THREADS="2"))
        assert int(p.stdout) > 1


FULL_COLLECTIONS_PROBE = (
    "import atexit, gc, sys; atexit.register(lambda: print(gc.get_stats()[2]['collections'], "
    "file=sys.stderr)); from bench.cli import main; main()")


def test_a_bench_process_does_not_rescan_its_libraries_in_full_collections(tmp_path):
    """Python's default thresholds give a spin-check three full collections; the bench's
    process entry leaves the libraries' objects unscanned for the whole of one."""
    p = subprocess.run([sys.executable, "-c", FULL_COLLECTIONS_PROBE, "run", "spin-check",
                        "--sim", "-q", "--out", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert int(p.stderr.splitlines()[-1]) == 0
