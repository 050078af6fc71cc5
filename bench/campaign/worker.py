"""What runs on a Dask worker: one campaign case in-process, and the kernel warm-up.

A case is a ``bench run`` through :func:`bench.session.run_session` (``compare``: its
legs one after the other, merged as ``procedures.compare`` merges them), so a case's
result.json is the one ``bench run`` would write. Every way a case can end comes back
as a value (status, reason, exit code); only a lost worker surfaces as a task error.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path as FsPath
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from bench.errors import EXIT_INTERNAL, BenchError

# a case's temporary run directory: bench-case-<worker pid>-<case id>-<random>
CASE_DIR_PREFIX = "bench-case-"


def run_case(procedure: str, case_id: str, seed: int, sets: list[str], out_root: str,
             keep_raw: bool) -> dict:
    """Run one case; return {case_id, exit_code, wall_s, cpu_s, result} (cpu_s: the CPU
    time of the task's thread, which runs the case's kernels, whatever the load). With
    ``keep_raw`` the run directory is ``out_root/cases/<case_id>/run``, with everything
    ``bench run`` writes; otherwise a temporary one, removed afterwards (only result.json
    is kept, by the caller), so the case draws no figures and records no Rerun view."""
    t0, cpu0 = time.perf_counter(), time.thread_time()
    if keep_raw:
        run_dir = FsPath(out_root) / "cases" / case_id / "run"
        if run_dir.exists():
            shutil.rmtree(run_dir)  # a case interrupted earlier starts afresh
    else:
        run_dir = FsPath(tempfile.mkdtemp(prefix=f"{CASE_DIR_PREFIX}{os.getpid()}-{case_id}-"))
    try:
        if procedure == "compare":
            code, result = _compare(run_dir, seed, sets, result_only=not keep_raw)
        else:
            from bench.session import run_session

            code, result = run_session(procedure, run_dir, sets=sets, seed=seed, sim=True,
                                       quiet=True, result_only=not keep_raw)
    except BenchError as exc:  # a user error of this case (its settings): its own code
        code = exc.exit_code
        result = {"procedure": procedure, "status": "failed", "reason": str(exc)}
    except BaseException as exc:  # noqa: BLE001 - a bug in one case must not stop the rest
        code = EXIT_INTERNAL
        result = {"procedure": procedure, "status": "failed",
                  "reason": f"internal error: {type(exc).__name__}: {exc}"}
    finally:
        if not keep_raw:
            shutil.rmtree(run_dir, ignore_errors=True)
    return {"case_id": case_id, "exit_code": int(code), "wall_s": time.perf_counter() - t0,
            "cpu_s": time.thread_time() - cpu0, "result": result, **_where()}


def sweep_dead_case_dirs(tmp_dir: str | None = None) -> int:
    """Remove the temporary case directories of worker processes that no longer run (a
    kill -9 of a campaign leaves those of its cases in flight); return how many. A
    worker sweeps when it starts, so the next campaign on the machine tidies up."""
    removed = 0
    for d in FsPath(tmp_dir or tempfile.gettempdir()).glob(CASE_DIR_PREFIX + "*"):
        pid_text = d.name[len(CASE_DIR_PREFIX):].split("-", 1)[0]
        if not pid_text.isdigit() or int(pid_text) == os.getpid() or _alive(int(pid_text)):
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed += 1
    return removed


def _alive(pid: int) -> bool:
    """True while ``pid`` runs: not gone, and not a zombie (a worker killed with its
    parent may wait a while to be reaped)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive, and not ours to tidy
        return True
    try:
        stat = FsPath(f"/proc/{pid}/stat").read_text()
    except OSError:  # gone meanwhile; or no /proc (not Linux): then as kill() said
        return not FsPath("/proc/self").exists()
    return stat[stat.rindex(")") + 2:][:1] not in ("Z", "X")


def _where() -> dict[str, Any]:
    """The worker's address and its process's resident memory after the case (MB), so
    the client can replace a worker that has grown (bench.campaign.engine)."""
    import psutil

    out: dict[str, Any] = {"rss_mb": psutil.Process().memory_info().rss / 2**20}
    try:
        from distributed import get_worker

        out["worker"] = get_worker().address
    except ValueError:  # not on a Dask worker (a direct call)
        pass
    return out


def _compare(run_dir: FsPath, seed: int, sets: list[str],
             result_only: bool) -> tuple[int, dict]:
    """The compare procedure's legs in this process, merged into its result.json form."""
    from bench import settings
    from bench.errors import EXIT_ABORTED, EXIT_OK
    from bench.session import run_session
    from procedures import compare

    cfg = settings.load_config(None, sets, seed=seed, sim=True)
    floor = cfg.settings.procedure.compare.noise_floor
    results: dict[str, dict] = {}
    codes: dict[str, int] = {}
    reasons = []
    for leg in compare.leg_dirs(floor):
        alignment = "truth" if leg == compare.FLOOR_LEG else leg.replace("_", "-")
        codes[leg], results[leg] = run_session(
            "nav-trial", run_dir / leg, sets=[*sets, f"procedure.nav-trial.alignment={alignment}"],
            seed=seed, sim=True, quiet=True, result_only=result_only)
        if results[leg].get("status") != "completed":
            reasons.append(f"{leg}: {results[leg].get('reason')}")
            break  # the merged result is failed already: save the other legs' time
    code = next((c for c in (EXIT_INTERNAL, 4, 2, EXIT_ABORTED) if c in codes.values()),
                EXIT_OK)
    status = "completed" if code == EXIT_OK and not reasons else (
        "aborted" if code == EXIT_ABORTED else "failed")
    merged: dict[str, Any] = {
        "procedure": compare.NAME, "status": status, "reason": "; ".join(reasons) or None,
        "backend": "sim",
        "duration_s": max(float(r.get("duration_s", 0.0)) for r in results.values()),
        **results}
    if status == "completed":
        merged["improvement"] = compare.improvement(results["self_calibration"],
                                                    results["rotation_alignment"])
        if floor:
            merged["improvement_at_noise_floor"] = compare.improvement(
                results[compare.FLOOR_LEG], results["rotation_alignment"])
    import json

    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "result.json").write_text(json.dumps(merged, indent=2))
    return code, merged


def warm_kernels() -> float:
    """Load (or, on a fresh checkout, compile) the compiled kernels in this process with a
    short direct spin-check; return its wall time in seconds. A file lock beside the
    numba cache lets one process per machine compile while the others wait, then load."""
    import fcntl

    from bench.session import run_session

    t0 = time.perf_counter()
    lock_dir = FsPath(__file__).resolve().parents[1] / "nav" / "__pycache__"
    lock_dir.mkdir(exist_ok=True)
    tmp = FsPath(tempfile.mkdtemp(prefix="bench-warm-"))
    with open(lock_dir / ".campaign-warm.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            run_session("spin-check", tmp, sets=["sim.transport=direct"], sim=True,
                        quiet=True)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
            shutil.rmtree(tmp, ignore_errors=True)
    return time.perf_counter() - t0


class WarmKernels(WorkerPlugin):
    """A Dask worker plugin: warm the kernels once when a worker starts, not per case."""

    name = "bench-warm-kernels"

    def setup(self, worker: Any) -> None:
        sweep_dead_case_dirs()
        try:
            worker.bench_warm_s = warm_kernels()
        except Exception as exc:  # noqa: BLE001 - a case then compiles on first use
            worker.bench_warm_s = None
            print(f"bench: worker {os.getpid()}: kernel warm-up failed: {exc}", flush=True)

    def teardown(self, worker: Any) -> None:
        return None
