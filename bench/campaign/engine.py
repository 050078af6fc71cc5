"""Run a campaign's cases as tasks on Dask distributed, resumably.

Layout of ``DIR``: ``campaign.json`` (the resolved spec the directory belongs to: a run of
another spec into it is refused, exit 2, so two campaigns' cases never mix), ``campaign.toml``
(the spec's text, as last run), ``cases/<case-id>/result.json``
(the case's result, as ``bench run`` writes it) and ``cases/<case-id>/case.json`` (seed,
overrides, exit code, wall time; written last, so its presence means "finished"), and
``cases.parquet`` (rebuilt from those files). A case is finished once its case.json is
there; a re-run skips it, unless it ended as a lost worker or an internal error, which
are retried. A kill -9 loses only the cases that were in flight.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path as FsPath
from typing import IO, Any

from bench.campaign.spec import Case, Spec, identity_changes, json_plain, parse_spec, tomllib
from bench.campaign.table import PARQUET, case_row, write_table
from bench.errors import EXIT_INTERNAL, EXIT_OK, ConfigError

RETRY_CODES = (EXIT_INTERNAL,)  # an internal error or a lost worker: tried again on resume
TABLE_EVERY_S = 10.0


def write_json(path: FsPath, data: Any) -> None:
    """Write JSON atomically (a kill leaves the old file or the new one, never half)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=float))
    os.replace(tmp, path)


def finished(out: FsPath, case_id: str) -> dict | None:
    """The recorded case.json of a finished case, or None when it must (re)run."""
    try:
        meta = json.loads((out / "cases" / case_id / "case.json").read_text())
    except (OSError, ValueError):
        return None
    if not (out / "cases" / case_id / "result.json").is_file():
        return None
    return None if meta.get("exit_code") in RETRY_CODES else meta


MARKER = "campaign.json"
EXPECTED_OUT = "expected a new or empty directory, or this spec's own campaign directory " \
               "to resume it"


def _recorded_identity(out: FsPath) -> tuple[dict | None, str]:
    """The spec identity ``out`` belongs to and where it was read (campaign.json; in a
    directory from before it, the spec text in campaign.toml), or None: no campaign."""
    marker = out / MARKER
    if marker.exists():
        try:
            ident = json.loads(marker.read_text(encoding="utf-8"))["spec"]
            if not isinstance(ident, dict):
                raise TypeError
        except (OSError, ValueError, KeyError, TypeError):
            raise ConfigError(f"--out {out}: {marker} is not the record `bench campaign "
                              f"run` writes (a JSON object with the spec); "
                              f"{EXPECTED_OUT}") from None
        return ident, str(marker)
    legacy = out / "campaign.toml"
    if legacy.is_file() and (out / "cases").is_dir():
        try:
            return parse_spec(tomllib.loads(legacy.read_text(encoding="utf-8")),
                              str(legacy)).identity(), str(legacy)
        except (OSError, ValueError, ConfigError):
            raise ConfigError(f"--out {out}: {legacy} is not a campaign spec; "
                              f"{EXPECTED_OUT}") from None
    return None, ""


def prepare_dir(spec: Spec, cases: list[Case], out: FsPath) -> None:
    """Make ``out`` this spec's campaign directory, or refuse (ConfigError, exit 2)
    before anything runs: ``out`` must be new or empty, or a campaign directory of the
    same resolved spec (``[set]`` included) whose finished cases ran with the overrides
    this spec gives them. A file, an unrelated non-empty directory, or another spec's
    campaign is never written into."""
    from bench.run_record import check_out_dir

    ident = spec.identity()
    try:
        in_use = out.is_dir() and any(out.iterdir())
    except PermissionError:
        raise ConfigError(f"--out {out}: the directory is not readable; "
                          f"{EXPECTED_OUT}") from None
    if not in_use:
        check_out_dir(out)  # a file, under a file, not writable: one line each
    else:
        recorded, where = _recorded_identity(out)
        if recorded is None:
            raise ConfigError(f"--out {out}: the directory exists, is not empty and is not "
                              f"a campaign directory (no {MARKER}); {EXPECTED_OUT}")
        if recorded != ident:
            diffs = identity_changes(ident, recorded, spec.source or "this spec", where)
            more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
            raise ConfigError(f"--out {out} is the campaign directory of another spec: "
                              + "; ".join(diffs[:3]) + more
                              + f"; expected a new or empty directory for {spec.source}")
        if not os.access(out, os.W_OK | os.X_OK):
            raise ConfigError(f"--out {out}: the directory is not writable; {EXPECTED_OUT}")
        for case in cases:
            meta = finished(out, case.case_id)
            if meta is None:
                continue
            ran = {"seed": meta.get("seed"), "overrides": meta.get("overrides")}
            now = json_plain({"seed": case.seed, "overrides": case.overrides})
            if ran != now:
                raise ConfigError(
                    f"--out {out}: case {case.case_id} there ran with seed "
                    f"{ran['seed']} and overrides {json.dumps(ran['overrides'])}, "
                    f"{spec.source} gives it seed {case.seed} and "
                    f"{json.dumps(now['overrides'])}; expected a new or empty directory "
                    f"for {spec.source}")
    out.mkdir(parents=True, exist_ok=True)
    if not (out / MARKER).exists():
        write_json(out / MARKER, {"spec": ident, "source": spec.source})
    (out / "cases").mkdir(exist_ok=True)
    if spec.source and FsPath(spec.source).is_file():
        (out / "campaign.toml").write_text(FsPath(spec.source).read_text(encoding="utf-8"),
                                           encoding="utf-8")


def record(out: FsPath, case: Case, outcome: dict) -> dict:
    """Persist one case's outcome: result.json, then case.json (the finished mark)."""
    d = out / "cases" / case.case_id
    d.mkdir(parents=True, exist_ok=True)
    write_json(d / "result.json", outcome["result"])
    meta = {"case_id": case.case_id, "seed": case.seed, "overrides": case.overrides,
            "exit_code": outcome["exit_code"], "wall_s": outcome["wall_s"],
            "cpu_s": outcome.get("cpu_s"),
            "status": outcome["result"].get("status"),
            "reason": outcome["result"].get("reason")}
    write_json(d / "case.json", meta)
    return meta


def rebuild_table(out: FsPath, cases: Iterable[Case], override_keys: list[str]) -> int:
    """Write ``cases.parquet`` from the finished cases' files; return its row count."""
    rows = []
    for case in cases:
        d = out / "cases" / case.case_id
        try:
            meta = json.loads((d / "case.json").read_text())
            result = json.loads((d / "result.json").read_text())
        except (OSError, ValueError):
            continue
        rows.append(case_row(meta, result))
    write_table(out / PARQUET, rows, override_keys)
    return len(rows)


class ProgressLine:
    """``campaign: 12/50 done, 1 failed, 2 running, ETA 5m10s``: redrawn on a terminal,
    one plain line per change (at most every few seconds) otherwise."""

    def __init__(self, total: int, stream: IO[str] | None = None, every_s: float = 5.0):
        self.total, self.stream, self.every_s = total, stream or sys.stderr, every_s
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.t0 = time.monotonic()
        self.last = 0.0
        self.last_text = ""

    def text(self, done: int, failed: int, running: int, new_done: int) -> str:
        left = self.total - done - failed
        el = time.monotonic() - self.t0
        eta = "-" if new_done == 0 else _duration(el / new_done * left)
        return (f"campaign: {done + failed}/{self.total} done, {failed} failed, "
                f"{running} running, ETA {eta if left else '0s'}")

    def show(self, done: int, failed: int, running: int, new_done: int,
             force: bool = False) -> None:
        text = self.text(done, failed, running, new_done)
        now = time.monotonic()
        if text == self.last_text and not force:
            return
        if not self.tty and not force and now - self.last < self.every_s:
            return
        self.last, self.last_text = now, text
        if self.tty:
            self.stream.write("\r" + text.ljust(79))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _duration(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{sec:02d}s" if m else f"{sec}s"


def open_client(workers: int | None, scheduler: str | None, dashboard: bool,
                say: Callable[[str], None]) -> tuple[Any, Any]:
    """A Dask client: on an existing scheduler, or a LocalCluster of worker processes
    bound to 127.0.0.1 (one thread each: the kernels are CPU-bound)."""
    import logging

    import dask
    from distributed import Client, LocalCluster

    # a loaded machine (cases hold the CPU for minutes) must not look like a dead worker;
    # nor a worker restarted twice within the cluster's lost-worker timeout, whose first
    # timer would close its nanny while the second restart is on its way (for ever short
    # of a worker then)
    dask.config.set({"distributed.comm.timeouts.connect": "120s",
                     "distributed.comm.timeouts.tcp": "600s",
                     "distributed.scheduler.worker-ttl": "1h",
                     "distributed.deploy.lost-worker-timeout": "1h"})

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError, OverflowError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: no Dask scheduler answers there "
                              f"({exc})") from None
        cluster = None
    else:
        import warnings

        n = workers or os.cpu_count() or 1
        with warnings.catch_warnings():  # "port 8787 in use": it takes another, on loopback
            warnings.filterwarnings("ignore", message="Port .* is already in use")
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", scheduler_port=0,
                                   dashboard_address="127.0.0.1:0" if dashboard else None,
                                   silence_logs=logging.CRITICAL)
        client = Client(cluster)
    if dashboard:
        say(f"campaign: dashboard at {client.dashboard_link}")
    return client, cluster


def run_order(cases: list[Case]) -> list[Case]:
    """The order cases start in: the first seed of every grid point, then the second, and
    so on, the points in a fixed shuffled order, so a campaign stopped part way has
    sampled the whole grid (with ``seeds.distinct`` each point counts its own seeds)."""
    import random

    point = {c.case_id: json.dumps(c.overrides, sort_keys=True, default=str) for c in cases}
    points = list(dict.fromkeys(point.values()))
    random.Random(0).shuffle(points)
    rank = {p: i for i, p in enumerate(points)}
    first: dict[str, int] = {}
    for c in cases:
        p = point[c.case_id]
        first[p] = min(first.get(p, c.seed), c.seed)
    return sorted(cases, key=lambda c: (c.seed - first[point[c.case_id]],
                                        rank[point[c.case_id]]))


def run_campaign(spec: Spec, cases: list[Case], out: FsPath, *, workers: int | None = None,
                 scheduler: str | None = None, dashboard: bool = False,
                 stream: IO[str] | None = None) -> dict:
    """Run the cases not yet finished in ``out``; return a summary (counts, exit code)."""
    from distributed import as_completed

    from bench.campaign.worker import WarmKernels, run_case

    stream = stream or sys.stderr
    say = lambda text: print(text, file=stream, flush=True)
    prepare_dir(spec, cases, out)
    override_keys = list(dict.fromkeys(k for c in cases for k in c.overrides))
    done = failed = 0
    codes: set[int] = set()
    todo = []
    for case in cases:
        meta = finished(out, case.case_id)
        if meta is None:
            todo.append(case)
        elif meta.get("status") == "completed":
            done += 1
        else:
            failed += 1
            codes.add(int(meta.get("exit_code", EXIT_INTERNAL)))
    skipped = len(cases) - len(todo)
    if skipped:
        say(f"campaign: {skipped} of {len(cases)} cases already finished in {out}; "
            f"running the other {len(todo)}")
    progress = ProgressLine(len(cases), stream)
    t0 = time.perf_counter()
    new = 0
    timing = {"cluster_s": 0.0, "run_s": 0.0, "bookkeeping_s": 0.0}
    if todo:
        client, cluster = open_client(workers, scheduler, dashboard, say)
        try:
            client.register_plugin(WarmKernels())
            timing["cluster_s"] = time.perf_counter() - t0  # up, and every worker warm
            t_run = time.perf_counter()
            by_key = {}
            futures = []
            for rank, case in enumerate(run_order(todo)):
                fut = client.submit(run_case, spec.procedure, case.case_id, case.seed,
                                    case.sets(), str(out.resolve()), spec.keep_raw,
                                    key=f"case-{case.case_id}-{os.getpid()}", pure=False,
                                    priority=len(todo) - rank)
                by_key[fut.key] = case
                futures.append(fut)
            last_table = time.monotonic()
            running = len(todo)
            progress.show(done, failed, min(running, _n_threads(client)), new, force=True)
            for fut in as_completed(futures):
                case = by_key[fut.key]
                exc = fut.exception()
                if exc is not None:
                    outcome = {"exit_code": EXIT_INTERNAL, "wall_s": 0.0,
                               "result": {"procedure": spec.procedure, "status": "failed",
                                          "reason": f"worker lost: {type(exc).__name__}: "
                                                    f"{exc}"}}
                else:
                    outcome = fut.result()
                fut.release()
                t_book = time.perf_counter()
                meta = record(out, case, outcome)
                running -= 1
                new += 1
                if meta["status"] == "completed":
                    done += 1
                else:
                    failed += 1
                    codes.add(int(meta["exit_code"]) or EXIT_INTERNAL)
                    say(f"campaign: case {case.case_id} {meta['status']}: {meta['reason']}")
                threads = _n_threads(client)
                progress.show(done, failed, min(running, threads), new)
                if running >= threads:  # a case waits for a thread: this worker takes it
                    _replace_if_grown(client, outcome, spec.worker_memory_mb, say)
                if time.monotonic() - last_table >= TABLE_EVERY_S:
                    rebuild_table(out, cases, override_keys)
                    last_table = time.monotonic()
                timing["bookkeeping_s"] += time.perf_counter() - t_book
            timing["run_s"] = time.perf_counter() - t_run
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    progress.show(done, failed, 0, new, force=True)
    progress.close()
    rows = rebuild_table(out, cases, override_keys)
    return {"cases": len(cases), "completed": done, "failed": failed, "ran": new,
            "skipped": skipped, "rows": rows, "wall_s": time.perf_counter() - t0, **timing,
            "exit_code": worst_code(codes)}


def _replace_if_grown(client: Any, outcome: dict, limit_mb: int,
                      say: Callable[[str], None]) -> None:
    """A worker whose process has passed ``limit_mb`` after a case is restarted by its
    nanny (a fresh process, warmed again by the plugin); a case it had started meanwhile
    goes back to the scheduler and runs again. Workers without a nanny are left alone.
    Asked only while a case waits for a thread: with none left, a restart only holds up
    the campaign's end (up to its 120 s timeout on a loaded host)."""
    addr, rss = outcome.get("worker"), outcome.get("rss_mb")
    if addr is None or rss is None or rss <= limit_mb:
        return
    try:
        client.restart_workers([addr], timeout=120, raise_for_error=True)
    except Exception as exc:  # noqa: BLE001 - no nanny, or it is gone: it goes on as it is
        say(f"campaign: worker {addr} at {rss:.0f} MB could not be restarted ({exc})")
        return
    say(f"campaign: worker {addr} restarted at {rss:.0f} MB (worker_memory_mb = {limit_mb})")


def worst_code(codes: set[int]) -> int:
    """0 when every case completed, else the most severe of the failed cases' codes."""
    for code in (EXIT_INTERNAL, 4, 2, 3):
        if code in codes:
            return code
    return max(codes, default=EXIT_OK)


def _n_threads(client: Any) -> int:
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - only for the progress line
        return 1
