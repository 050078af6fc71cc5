"""The runner against its math, in one run on one machine; prints one JSON object.

Ratios (medians of ``--repeats`` runs each, all measured in this one invocation):

- ``nav_trial_run_over_replay``: ``bench run nav-trial --sim`` / ``bench replay`` of
  that run (wall time, and CPU time of the process and its threads);
- ``self_calibration_run_over_replay``: the same for ``self-calibration``;
- ``cpu_per_sample_over_strapdown``: CPU seconds per IMU sample of the whole nav-trial
  run / the strapdown kernel's seconds per sample (forward navigation of the same
  number of increments, in this process, measured right before and after that run: the
  machine's speed drifts by tens of percent within minutes), the median over the runs;
- ``cpu_per_sample_marginal_over_strapdown``: the same per sample, but of what one more
  sample costs: the CPU difference between the full nav-trial and one with half the
  navigation (``nav.duration_s``), over the difference in samples; start-up, bring-up
  and the report, which do not grow with the run, drop out (``--skip marginal``);
- ``spin_check_cold_over_warm``: the first ``bench run spin-check --sim`` on an empty
  numba cache (a fresh ``NUMBA_CACHE_DIR``) / the next one on that cache.

Absolute times are printed too, with the CPU model: they vary with the machine and
its load, the ratios much less. The runs allow the IMU 10 s of wall-clock silence
(``imu.silence_s``) so that a heavily shared machine measures instead of faulting; it
changes no byte of a simulated run.

    python benchmarks/bench_runner_ratios.py [--repeats 3] [--skip nav,selfcal,cold]

The commands run in the caller's directory with the caller's environment as it was
when this script started, but with Python's bytecode cache on (``PYTHONDONTWRITEBYTECODE``
dropped; ``bytecode_cache_forced_on`` says it was set). To measure another checkout, run
from outside any checkout with ``PYTHONPATH=<checkout>`` (a checkout in the working
directory comes first).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import cpu_model

ROOT = Path(__file__).resolve().parent.parent
CHILD_ENV = dict(os.environ)  # before this process imports the bench, which sets a variable
# Python's bytecode cache on, as Python's default and .ci/run have it: without it every
# command compiles the project's modules from source first (about 0.5-0.9 CPU-s a run)
BYTECODE_CACHE_OFF = CHILD_ENV.pop("PYTHONDONTWRITEBYTECODE", None) is not None


def timed(cmd: list[str], env: dict | None = None) -> tuple[float, float, int]:
    """(wall s, CPU s of the child: user + system, exit code) of one command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    code = subprocess.run(cmd, capture_output=True, env=CHILD_ENV if env is None else env
                          ).returncode
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, code


LOADED = ("--set", "imu.silence_s=10")


def bench(*args: str) -> list[str]:
    return [sys.executable, "-m", "bench", *args]


def run_and_replay(procedure: str, repeats: int, *extra: str,
                   probe: StrapdownProbe | None = None) -> dict:
    """Medians of run and replay wall/CPU, and the samples of the last run. With a
    ``probe``, the strapdown kernel's seconds per sample are measured right before and
    after each run (their mean: ``kernel_s``), so each run has its own ratio on the
    machine's speed of that moment."""
    rows, kernel = [], []
    samples = 0
    for _ in range(repeats):
        before = probe.measure() if probe is not None and probe.ready else None
        with tempfile.TemporaryDirectory() as d:
            run_dir, rep_dir = Path(d) / "run", Path(d) / "replay"
            rw, rc, code = timed(bench("run", procedure, "--sim", "-q", *LOADED, *extra,
                                       "--out", str(run_dir)))
            if code != 0:
                raise SystemExit(f"bench run {procedure} --sim failed with exit {code}")
            res = json.loads((run_dir / "result.json").read_text())
            samples = int(res["imu"]["samples"])
            if probe is not None:
                probe.prepare(samples)
                after = probe.measure()
                kernel.append(after if before is None else 0.5 * (before + after))
            pw, pc, code = timed(bench("replay", str(run_dir), "--out", str(rep_dir)))
            if code != 0:
                raise SystemExit(f"bench replay of {procedure} failed with exit {code}")
            rows.append((rw, rc, pw, pc))
    med = [statistics.median(c) for c in zip(*rows)]
    out = {"samples": samples, "run_wall_s": med[0], "run_cpu_s": med[1],
           "replay_wall_s": med[2], "replay_cpu_s": med[3],
           "run_over_replay_wall": statistics.median(r[0] / r[2] for r in rows),
           "run_over_replay_cpu": statistics.median(r[1] / r[3] for r in rows),
           "all": [[round(x, 3) for x in r] for r in rows]}
    if kernel:
        out["kernel_s_per_sample"] = kernel
        out["cpu_per_sample_over_strapdown_each"] = [
            round(r[1] / samples / k, 2) for r, k in zip(rows, kernel)]
    return out


class StrapdownProbe:
    """The strapdown kernel's seconds per sample over the run's number of increments,
    measured on demand (``measure``: the median of ``repeats`` passes)."""

    def __init__(self, repeats: int) -> None:
        self.repeats, self.samples = repeats, 0

    @property
    def ready(self) -> bool:
        return self.samples > 0

    def prepare(self, samples: int) -> None:
        if samples == self.samples:
            return
        sys.path.insert(0, str(ROOT))
        sys.path.insert(0, str(ROOT / "benchmarks"))
        import numpy as np
        from bench_strapdown import synthesize

        from bench.nav.attitude import DEG
        from bench.nav.strapdown import NavState, navigate

        self.samples, rate = samples, 200.0
        self._dth, self._dv = synthesize(samples / rate / 3600.0, rate)
        self._state = NavState.at_rest(np.eye(3), 39.9 * DEG, 116.4 * DEG, 50.0)
        self._navigate = navigate
        navigate(self._state, self._dth[:10], self._dv[:10], rate)  # load the kernel

    def measure(self) -> float:
        per = []
        for _ in range(self.repeats):
            t0 = time.process_time()
            self._navigate(self._state, self._dth, self._dv, 200.0, record_every=200)
            per.append((time.process_time() - t0) / self._dth.shape[0])
        return statistics.median(per)


def strapdown_s_per_sample(samples: int, repeats: int) -> float:
    """Median seconds per sample of forward navigation over ``samples`` increments."""
    probe = StrapdownProbe(repeats)
    probe.prepare(samples)
    return probe.measure()


def cold_warm(repeats: int) -> dict:
    rows = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as d:
            env = dict(CHILD_ENV, NUMBA_CACHE_DIR=cache)
            cw, cc, code1 = timed(bench("run", "spin-check", "--sim", "-q", *LOADED,
                                        "--out", f"{d}/cold"), env)
            ww, wc, code2 = timed(bench("run", "spin-check", "--sim", "-q", *LOADED,
                                        "--out", f"{d}/warm"), env)
            if code1 or code2:
                raise SystemExit(f"spin-check failed: exit {code1} / {code2}")
            rows.append((cw, cc, ww, wc))
    med = [statistics.median(c) for c in zip(*rows)]
    return {"cold_wall_s": med[0], "cold_cpu_s": med[1], "warm_wall_s": med[2],
            "warm_cpu_s": med[3],
            "cold_over_warm_wall": statistics.median(r[0] / r[2] for r in rows),
            "cold_over_warm_cpu": statistics.median(r[1] / r[3] for r in rows),
            "all": [[round(x, 3) for x in r] for r in rows]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--skip", default="", help="comma list of nav, marginal, selfcal, cold")
    args = p.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    out: dict = {"benchmark": "runner ratios", "cpu_model": cpu_model(),
                 "cpus": os.cpu_count(), "load_average": os.getloadavg(),
                 "repeats": args.repeats, "bytecode_cache_forced_on": BYTECODE_CACHE_OFF}
    if "nav" not in skip:
        nav = run_and_replay("nav-trial", args.repeats, probe=StrapdownProbe(3))
        kernel = statistics.median(nav["kernel_s_per_sample"])
        nav["cpu_per_sample_us"] = nav["run_cpu_s"] / nav["samples"] * 1e6
        nav["strapdown_per_sample_us"] = kernel * 1e6
        out["nav_trial"] = nav
        out["nav_trial_run_over_replay"] = nav["run_over_replay_wall"]
        # each run over the kernel measured beside it: the machine's speed drifts
        out["cpu_per_sample_over_strapdown"] = statistics.median(
            nav["cpu_per_sample_over_strapdown_each"])
        out["cpu_per_sample_over_strapdown_of_medians"] = nav["run_cpu_s"] / nav["samples"] / kernel
        if "marginal" not in skip:
            half = run_and_replay("nav-trial", args.repeats, "--set", "nav.duration_s=5940")
            d_samples = nav["samples"] - half["samples"]
            d_cpu = nav["run_cpu_s"] - half["run_cpu_s"]
            out["nav_trial_half"] = half
            out["marginal_cpu_per_sample_us"] = d_cpu / d_samples * 1e6
            out["cpu_per_sample_marginal_over_strapdown"] = d_cpu / d_samples / kernel
            out["replay_marginal_cpu_per_sample_over_strapdown"] = \
                (nav["replay_cpu_s"] - half["replay_cpu_s"]) / d_samples / kernel
    if "selfcal" not in skip:
        sc = run_and_replay("self-calibration", args.repeats)
        out["self_calibration"] = sc
        out["self_calibration_run_over_replay"] = sc["run_over_replay_wall"]
    if "cold" not in skip:
        cw = cold_warm(args.repeats)
        out["spin_check"] = cw
        out["spin_check_cold_over_warm"] = cw["cold_over_warm_wall"]
    out["targets"] = {"nav_trial_run_over_replay": 2.0, "self_calibration_run_over_replay": 2.0,
                      "cpu_per_sample_over_strapdown": 20.0, "spin_check_cold_over_warm": 2.5}
    out["load_average_end"] = os.getloadavg()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
