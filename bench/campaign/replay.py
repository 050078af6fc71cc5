"""``bench campaign replay RUN_DIR... --out DIR``: re-process recorded runs on Dask.

Each recorded run (a ``bench run`` directory with ``config.toml``, ``raw/`` and its
``result.json``; a compare run stands for its legs) is one task that runs the same
processing as ``bench replay`` with today's code, into ``DIR/<run>/``. Then every figure
of the new result is set against the run's recorded one: ``DIR/changes.parquet`` (one
row per run and figure: recorded, replayed, change) and ``DIR/changes.md`` (the figures
that changed, per run).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path as FsPath
from typing import Any

from bench.campaign.table import flatten_result
from bench.errors import EXIT_INTERNAL, EXIT_OK, ConfigError


def recorded_runs(dirs: list[FsPath]) -> list[tuple[str, FsPath]]:
    """(name, directory) of every recorded run to replay; exit 2 before anything runs
    when one is not a recording, or one ``bench replay`` refuses."""
    from bench.recording import open_recording, require_imu_data

    runs: list[tuple[str, FsPath]] = []
    for d in dirs:
        res_path = d / "result.json"
        try:
            res = json.loads(res_path.read_text())
        except (OSError, ValueError):
            raise ConfigError(f"{d} is not a recorded run: expected its result.json "
                              "there") from None
        legs = [d / leg for leg in ("self_calibration", "rotation_alignment", "noise_floor")
                if res.get("procedure") == "compare" and (d / leg).is_dir()]
        for run in legs or [d]:
            raw = run / "raw"
            if not (run / "config.toml").is_file() or not raw.is_dir():
                raise ConfigError(f"{run} is not a recorded run: expected config.toml and "
                                  "raw/ in it")
            require_imu_data(run)
            open_recording(run)  # the checks of `bench replay`, before any worker starts
            name = run.name if not legs else f"{d.name}.{run.name}"
            taken = {n for n, _ in runs}
            base, i = name, 2
            while name in taken:
                name, i = f"{base}-{i}", i + 1
            runs.append((name, run))
    return runs


def replay_task(run_dir: str, out_dir: str) -> dict:
    """On a worker: ``bench replay`` of one run; the new result (or why it failed)."""
    from bench.replay import replay

    t0 = time.perf_counter()
    try:
        code, result = replay(FsPath(run_dir), FsPath(out_dir))
    except Exception as exc:  # noqa: BLE001 - one bad recording must not stop the rest
        from bench.errors import BenchError

        code = exc.exit_code if isinstance(exc, BenchError) else EXIT_INTERNAL
        result = {"status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
    return {"exit_code": code, "wall_s": time.perf_counter() - t0, "result": result}


def figure_changes(recorded: dict, replayed: dict) -> list[dict[str, Any]]:
    """Every figure of either result: recorded, replayed, and their difference."""
    a, b = flatten_result(recorded), flatten_result(replayed)
    a.pop("replay_of", None)
    b.pop("replay_of", None)
    rows = []
    for key in list(dict.fromkeys([*a, *b])):
        x, y = a.get(key), b.get(key)
        change, same = None, x == y
        if isinstance(x, (int, float)) and isinstance(y, (int, float)) and \
                not isinstance(x, bool) and not isinstance(y, bool):
            change = float(y) - float(x)
            same = same or (math.isnan(x) and math.isnan(y))
        rows.append({"figure": key, "recorded": None if x is None else str(x),
                     "replayed": None if y is None else str(y), "change": change,
                     "changed": not same})
    return rows


def replay_runs(dirs: list[FsPath], out: FsPath, *, workers: int | None = None,
                scheduler: str | None = None) -> dict:
    """Replay every run as a Dask task; write the changes table; return a summary."""
    import sys

    from distributed import as_completed

    from bench.campaign.engine import open_client, write_json
    from bench.run_record import check_out_dir

    # as `bench replay` and `bench run`: a new or empty directory, never one that holds
    # anything else (an earlier replay included), nor a file; checked first, as theirs
    check_out_dir(out)
    runs = recorded_runs(dirs)
    out.mkdir(parents=True, exist_ok=True)
    say = lambda text: print(text, file=sys.stderr, flush=True)
    client, cluster = open_client(workers or min(len(runs), _cores()), scheduler, False, say)
    outcomes: dict[str, dict] = {}
    try:
        futs = {client.submit(replay_task, str(run.resolve()), str((out / name).resolve()),
                              key=f"replay-{name}", pure=False): name for name, run in runs}
        for fut in as_completed(list(futs)):
            name = futs[fut]
            exc = fut.exception()
            outcomes[name] = fut.result() if exc is None else {
                "exit_code": EXIT_INTERNAL, "wall_s": 0.0,
                "result": {"status": "failed", "reason": f"worker lost: {exc}"}}
            say(f"campaign replay: {len(outcomes)}/{len(runs)} done ({name}: "
                f"{outcomes[name]['result'].get('status')})")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    rows, lines = [], ["# Replay: every figure against the recorded result", ""]
    codes = []
    for name, run in runs:
        o = outcomes[name]
        codes.append(o["exit_code"])
        if o["exit_code"] != EXIT_OK:
            lines += [f"## {name} ({run})", "", f"replay failed: {o['result']['reason']}", ""]
            continue
        recorded = json.loads((run / "result.json").read_text())
        changes = figure_changes(recorded, o["result"])
        rows += [{"run": name, "run_dir": str(run), **c} for c in changes]
        changed = [c for c in changes if c["changed"]]
        lines += [f"## {name} ({run})", "",
                  f"{len(changes)} figures, {len(changed)} changed "
                  f"(replay {o['wall_s']:.1f} s).", ""]
        if changed:
            lines += ["| figure | recorded | replayed | change |", "|---|---|---|---|"]
            lines += [f"| {c['figure']} | {c['recorded']} | {c['replayed']} | "
                      f"{_change(c['change'])} |" for c in changed]
            lines.append("")
    _write_changes(out / "changes.parquet", rows)
    (out / "changes.md").write_text("\n".join(lines) + "\n")
    write_json(out / "replay.json", {n: {k: v for k, v in o.items() if k != "result"}
                                     for n, o in outcomes.items()})
    worst = next((c for c in (EXIT_INTERNAL, 4, 2, 3) if c in codes), EXIT_OK)
    return {"runs": len(runs), "replayed": codes.count(EXIT_OK), "exit_code": worst}


def _change(x: float | None) -> str:
    return "-" if x is None else f"{x:.6g}"


def _write_changes(path: FsPath, rows: list[dict]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = pa.schema([("run", pa.string()), ("run_dir", pa.string()),
                        ("figure", pa.string()), ("recorded", pa.string()),
                        ("replayed", pa.string()), ("change", pa.float64()),
                        ("changed", pa.bool_())])
    pq.write_table(pa.Table.from_pylist(rows, schema=schema), path)


def _cores() -> int:
    import os

    return os.cpu_count() or 1
