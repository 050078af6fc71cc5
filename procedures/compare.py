"""compare: the same simulated sensor aligned both ways, each followed by the same trial.

Two ``nav-trial`` runs with identical settings and seed (so the same World, sensor errors
and noise), one with ``alignment = "self-calibration"`` and one with
``"rotation-alignment"``, run as two processes in parallel (one per core). Each leg is a
complete ``bench run`` (its own wire-level emulators, recorder, result.json, report) in
``OUT/self_calibration`` and ``OUT/rotation_alignment``. The merged ``OUT/result.json``
is ``{"procedure": "compare", "status", "reason", "backend", "duration_s",
"self_calibration": {...}, "rotation_alignment": {...}, "improvement": {"north": ..,
"east": ..}}``, the improvement being the fractional reduction of the largest north and
east velocity errors: ``1 - |self| / |rotation|``.

Entry points: ``run(cfg, out_dir, args) -> exit code`` for ``bench run compare`` (a
``MultiRunProcedure``, bench/contracts.py), and ``python -m procedures.compare OUT_DIR
[bench run options]``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np

from bench.contracts import Chain
from bench.errors import EXIT_ABORTED, EXIT_FAULT, EXIT_INTERNAL, EXIT_OK, EXIT_USAGE, ConfigError
from bench.settings import Settings, of
from bench.settings.procedures import Compare as CompareSettings

if TYPE_CHECKING:
    from bench.path import Path

NAME = "compare"
DESCRIPTION = ("self-calibration vs rotation-only alignment on the same simulated sensor, "
               "each followed by the same nav-trial, two legs in parallel")
SETTINGS = CompareSettings  # [procedure.compare]
LEGS = ("self_calibration", "rotation_alignment")
FLOOR_LEG = "noise_floor"
# leg exit codes in order of precedence for the merged exit code
_PRECEDENCE = (EXIT_INTERNAL, EXIT_FAULT, EXIT_USAGE, EXIT_ABORTED, EXIT_OK)


def improvement(self_cal: dict, rotation: dict) -> dict:
    """1 - |self| / |rotation| of the largest north and east velocity errors."""
    a = self_cal["navigation"]["max_abs_velocity_error_mps"]
    b = rotation["navigation"]["max_abs_velocity_error_mps"]
    return {k: float(1.0 - a[k] / b[k]) if b[k] > 0 else None for k in ("north", "east")}


def leg_dirs(noise_floor: bool) -> tuple[str, ...]:
    """The legs of a compare run, in the order they are reported."""
    return LEGS + ((FLOOR_LEG,) if noise_floor else ())


def build_path(cfg: object) -> Path:
    """The longer leg's path (self-calibration alignment then the trial), for listings."""
    from procedures import nav_trial

    return nav_trial.build_path(_leg_settings(cfg, "self_calibration"))


def _leg_settings(cfg: object, leg: str) -> Settings:
    """The run's settings with procedure.nav-trial.alignment set to the leg's."""
    s = of(cfg)
    trial = s.procedure.nav_trial.model_copy(update={"alignment": leg.replace("_", "-")})
    return s.model_copy(update={"procedure": s.procedure.model_copy(
        update={"nav_trial": trial})})


def make_chain(cfg: dict) -> Chain:
    """compare is several runs, not one chain: say how to run it (exit 2)."""
    raise ConfigError("procedure compare runs two nav-trial legs, not one chain: use "
                      "`bench run compare` or `python -m procedures.compare OUT_DIR --sim`")


def leg_args(args: Any) -> list[str]:
    """The ``bench run`` options of a compare run, to pass on to both legs."""
    out: list[str] = []
    if getattr(args, "sim", False):
        out.append("--sim")
    for flag in ("config", "seed", "speed"):
        value = getattr(args, flag, None)
        if value is not None:
            out += [f"--{flag}", str(value)]
    for kv in getattr(args, "set", None) or []:
        out += ["--set", kv]
    return out


def run(cfg: object, out_dir: str | FsPath, args: Any) -> int:
    """``bench run compare``: both legs in parallel, merged result; the exit code."""
    legs = leg_args(args)
    _require_sim(legs)
    floor = of(cfg).procedure.compare.noise_floor
    res = run_compare(out_dir, legs, noise_floor=floor,
                      progress=not getattr(args, "quiet", False))
    return int(res.get("exit_code", EXIT_INTERNAL))


def _require_sim(bench_args: list[str]) -> None:
    """Both legs at once need two benches: on hardware they would share one table."""
    if "--sim" not in bench_args:
        raise ConfigError("procedure compare runs two legs at the same time on the same "
                          "simulated sensor: expected --sim (on hardware run self-calibration "
                          "and rotation-alignment nav-trials one after the other)")


def _merged_code(codes: dict[str, int]) -> int:
    for code in _PRECEDENCE:
        if code in codes.values():
            return code
    return max(codes.values())


class _LegOutput:
    """Collects a leg's stderr (for its failure reason) and keeps its latest progress
    line from stdout (the leg's plain progress lines, written when not on a terminal)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.latest = ""
        self.stderr: list[str] = []
        self._threads = [threading.Thread(target=self._lines, args=(proc.stdout, True),
                                          daemon=True),
                         threading.Thread(target=self._lines, args=(proc.stderr, False),
                                          daemon=True)]
        for t in self._threads:
            t.start()

    def _lines(self, stream: Any, progress: bool) -> None:
        for line in stream:
            if progress:
                if line.startswith("nav-trial: "):  # not the leg's closing line
                    self.latest = line.strip()
            else:
                self.stderr.append(line)

    def join(self) -> str:
        for t in self._threads:
            t.join(timeout=5.0)
        return "".join(self.stderr)


def progress_line(latest: dict[str, str]) -> str:
    """One line for all legs from each leg's own latest progress line
    (``nav-trial: <phase> <t>/<total> s <pct>% ETA <eta> s ...``): leg, percent, ETA."""
    parts = []
    for leg, line in latest.items():
        words = line.split()
        pct = next((w for w in words if w.endswith("%")), "-")
        eta = next((f"ETA {words[i + 1]} s" for i, w in enumerate(words[:-1])
                    if w == "ETA" and words[i + 1] != "-"), "")
        parts.append(f"{leg.replace('_', ' ')} {pct} {eta}".rstrip())
    return "compare: " + " | ".join(parts)


def run_compare(out_dir: str | FsPath, bench_args: list[str], *,
                noise_floor: bool = False, progress: bool = False,
                every_s: float = 5.0) -> dict:
    """Run the legs in parallel, merge, write result.json and report.md; return it
    (with ``exit_code``). With ``progress`` one line every ``every_s`` s says how far each
    leg is. Ctrl-C / SIGTERM are passed on to the legs, which stop their tables and
    write their own aborted results; the merged result says so."""
    out = FsPath(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    procs: dict[str, subprocess.Popen] = {}
    outputs: dict[str, _LegOutput] = {}
    legs = leg_dirs(noise_floor)
    for leg in legs:
        alignment = "truth" if leg == FLOOR_LEG else leg.replace("_", "-")
        cmd = [sys.executable, "-m", "bench", "run", "nav-trial", *bench_args,
               *(() if progress else ("-q",)),
               "--set", f"procedure.nav-trial.alignment={alignment}",
               "--out", str(out / leg)]
        procs[leg] = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True,
                                      env={**os.environ, "BENCH_PROGRESS_EVERY_S": "1"})
        outputs[leg] = _LegOutput(procs[leg])
    stop: dict[str, str | None] = {"signal": None}

    def _forward(signum: int, frame: Any) -> None:
        stop["signal"] = signal.Signals(signum).name
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)

    old = {s: signal.signal(s, _forward) for s in (signal.SIGINT, signal.SIGTERM)}
    printed = ""

    def _show() -> None:
        nonlocal printed
        latest = {leg: o.latest for leg, o in outputs.items() if o.latest}
        line = progress_line(latest) if latest else printed
        if line != printed:
            printed = line
            print(line, flush=True)

    try:
        last_print = time.monotonic()
        while any(p.poll() is None for p in procs.values()):
            time.sleep(0.2)
            if progress and time.monotonic() - last_print >= every_s:
                last_print = time.monotonic()
                _show()
        errs = {leg: outputs[leg].join() for leg in procs}
        if progress:  # where each leg ended
            _show()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    codes = {leg: p.returncode for leg, p in procs.items()}
    results: dict[str, dict] = {}
    reasons = []
    for leg in legs:
        f = out / leg / "result.json"
        try:
            results[leg] = json.loads(f.read_text())
        except (OSError, ValueError):
            tail = (errs[leg] or "").strip().splitlines()
            results[leg] = {"procedure": "nav-trial", "status": "failed",
                            "reason": f"no result.json ({tail[-1] if tail else 'no output'})"}
            codes[leg] = codes[leg] or EXIT_INTERNAL
        if results[leg].get("status") != "completed":
            reasons.append(f"{leg}: {results[leg].get('reason')}")
    code = _merged_code(codes)
    if stop["signal"] and code == EXIT_OK:
        code = EXIT_ABORTED
    status = "completed" if code == EXIT_OK and not reasons else (
        "aborted" if code == EXIT_ABORTED else "failed")
    if stop["signal"]:
        reasons.insert(0, f"stopped by {stop['signal']}")
    merged: dict[str, Any] = {
        "procedure": NAME, "status": status, "reason": "; ".join(reasons) or None,
        "backend": results["self_calibration"].get("backend"),
        "duration_s": max(float(r.get("duration_s", 0.0)) for r in results.values()),
        "wall_s": time.perf_counter() - t0, **results}
    if status == "completed":
        merged["improvement"] = improvement(results["self_calibration"],
                                            results["rotation_alignment"])
        if noise_floor:
            # the largest improvement any alignment could give against this sensor noise
            merged["improvement_at_noise_floor"] = improvement(results[FLOOR_LEG],
                                                               results["rotation_alignment"])
    (out / "result.json").write_text(json.dumps(merged, indent=2))
    _write_report(out, merged)
    merged["exit_code"] = code
    return merged


def _write_report(out: FsPath, merged: dict) -> None:
    from bench.report import write_report

    hist = {}
    for leg in leg_dirs(FLOOR_LEG in merged):
        h = (merged.get(leg, {}).get("navigation") or {}).get("velocity_error_history")
        if h:
            v = np.zeros((len(h["time_s"]), 3))
            v[:, 0], v[:, 2] = h["north_mps"], h["east_mps"]
            hist[leg] = {"time_s": np.asarray(h["time_s"]), "vel_err_n_mps": v}
    try:
        write_report(out, merged, hist)
    except Exception as exc:  # noqa: BLE001 - a report problem never changes the result
        print(f"bench: compare report.md not written: {exc}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0].startswith("-"):
        print("usage: python -m procedures.compare OUT_DIR [bench run options]",
              file=sys.stderr)
        return EXIT_USAGE
    try:
        _require_sim(argv[1:])
    except ConfigError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return EXIT_USAGE
    res = run_compare(argv[0], argv[1:])
    print(json.dumps({"status": res["status"], "reason": res["reason"],
                      "improvement": res.get("improvement"), "wall_s": res["wall_s"]}))
    return int(res["exit_code"])


if __name__ == "__main__":
    raise SystemExit(main())
