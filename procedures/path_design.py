"""``bench path design``: search self-calibration paths for the lowest Table 7 bound.

A design is:
- the calibration turns: a list of (axis, degrees) with degrees in +-90, +-180, +-360,
  inner (always about the IMU's y) or outer (about the IMU's x or z, depending on the
  inner angle), followed by the homing moves that bring both gimbals back to 0;
- a weight per dwell: the calibration time left after the turns is shared out in
  proportion, above a minimum rest of ``MIN_DWELL_S``;
- the rate and acceleration of the turns (up to the table limits);
- the split: the calibration length; the rest of the budget is forward/reverse azimuth
  rotation for the fine alignment (``fine_turns`` turns of 360 deg);
- the dwell in which the i0 coarse alignment ends (phase ``coarse-alignment``), between
  ``MIN_COARSE_S`` and ``MAX_COARSE_S``. The chain navigates the coarse window twice
  (reverse, then forward); the forward pass's covariance starts from the prior, so the
  bound does not depend on where the window ends, and the cap keeps designs within the
  built-in's 305 s, the window the Monte Carlo checks cover.

The score is ``worst_normalised`` of ``procedures.path_bound.predict`` (the chain's
filter, covariance only) under the scenario's noise model, at the configuration's own
IMU rate and filter step, so a candidate's score is the bound `bench path check
--covariance` prints for it. It is an
evolutionary search from the built-in turn list and random designs: the best designs
so far are mutated (an angle, an axis, a turn inserted, removed or swapped, the dwell
weights, the split, the rate) and kept when they score better.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from pathlib import Path as FsPath

import numpy as np

from bench import pathfile
from bench.errors import EXIT_OK, ConfigError, PathLimitError
from bench.nav.trapezoid import move_duration_s
from bench.path import Path, Step
from bench.settings import of
from bench.settings.procedures import SelfCalibration
from bench.table_limits import path_limits
from drivers.table.base import Axis
from procedures import alignment_paths as ap
from procedures.path_bound import MAX_SAMPLES, max_duration_s, predict

ANGLES = (90.0, -90.0, 180.0, -180.0, 360.0, -360.0)
MIN_DWELL_S = 3.0
INITIAL_DWELL_S = 10.0
MIN_COARSE_S = 100.0
MAX_COARSE_S = 305.0
MIN_FINE_S = 100.0
FINE_ACCEL_DEG_S2 = 20.0
FINE_GAP_S = 1.5
SEARCH_SETTINGS = ("imu.rate_hz=100", "procedure.self-calibration.filter_step_samples=5")


@dataclass
class Design:
    turns: list[tuple[Axis, float]]
    weights: list[float]
    cal_s: float
    rate_deg_s: float
    accel_deg_s2: float
    fine_turns: int = 8
    coarse_dwell: int = -1            # index of the dwell where coarse alignment ends
    fine_accel_deg_s2: float = 20.0
    score: float = math.inf
    result: dict = field(default_factory=dict)


def _homing(turns: list[tuple[Axis, float]]) -> list[tuple[Axis, float]]:
    inner = sum(d for a, d in turns if a is Axis.INNER)
    outer = sum(d for a, d in turns if a is Axis.OUTER)
    out = []
    for axis, total in ((Axis.OUTER, outer), (Axis.INNER, inner)):
        back = -math.remainder(total, 360.0)
        if abs(back) > 1e-9:
            out.append((axis, back))
        # a whole number of turns left over needs no move: the gimbal is back at 0 mod 360
    return out


def build(d: Design, budget_s: float, name: str = "designed") -> Path:
    """The path of a design; ValueError when it does not fit the budget."""
    turns = list(d.turns) + _homing(d.turns)
    moving = sum(move_duration_s(a, d.rate_deg_s, d.accel_deg_s2) for _, a in turns)
    free = d.cal_s - INITIAL_DWELL_S - moving - MIN_DWELL_S * len(turns)
    if free < 0 or budget_s - d.cal_s < MIN_FINE_S:
        raise ValueError("does not fit")
    w = np.resize(np.asarray(d.weights, float), len(turns))
    dwell = MIN_DWELL_S + free * w / w.sum()
    steps, t, rests = [], INITIAL_DWELL_S, []
    for (axis, angle), rest in zip(turns, dwell):
        steps.append(Step(t, axis, "move_by", angle, d.rate_deg_s, d.accel_deg_s2))
        t += move_duration_s(angle, d.rate_deg_s, d.accel_deg_s2)
        rests.append((t, t + rest))
        t += rest
    coarse = [r for r in rests if MIN_COARSE_S <= 0.5 * (r[0] + r[1]) <= MAX_COARSE_S]
    if not coarse:
        raise ValueError("no rest for the coarse alignment")
    k = min(max(d.coarse_dwell, -len(coarse)), len(coarse) - 1)
    coarse_s = round(0.5 * (coarse[k][0] + coarse[k][1]), 3)
    steps += ap._back_and_forth(d.cal_s, budget_s - d.cal_s, d.fine_turns, 360.0,
                                d.fine_accel_deg_s2, FINE_GAP_S)
    return Path(name, budget_s, steps,
                [(0.0, coarse_s, "coarse-alignment"), (0.0, d.cal_s, "calibration"),
                 (d.cal_s, budget_s, "fine-alignment")])


def builtin_design(cfg: dict) -> Design:
    """The built-in path as a design (its turns, equal dwells, its split), its rates
    capped at the table limits of cfg."""
    s = SelfCalibration().model_dump()  # the built-in path's settings
    limits = path_limits(cfg).values()
    rate_max = min(lim.max_rate_deg_s for lim in limits)
    accel_max = min(lim.max_accel_deg_s2 for lim in limits)
    turns = list(ap.CALIBRATION_TURNS[:-2])   # the last two are its homing moves
    return Design(turns, [1.0] * len(ap.CALIBRATION_TURNS), s["calibration_s"],
                  min(s["calibration_rate_deg_s"], rate_max),
                  min(s["calibration_accel_deg_s2"], accel_max), int(s["fine_turns"]),
                  fine_accel_deg_s2=min(s["fine_accel_deg_s2"], accel_max))


def _mutate(d: Design, rng: np.random.Generator, budget_s: float, rate_max: float,
            accel_max: float) -> Design:
    n = copy.deepcopy(d)
    n.score, n.result = math.inf, {}
    for _ in range(int(rng.integers(1, 4))):
        kind = int(rng.integers(0, 10))
        k = int(rng.integers(0, len(n.turns))) if n.turns else 0
        if kind == 0 and n.turns:
            n.turns[k] = (n.turns[k][0], float(rng.choice(ANGLES)))
        elif kind == 1 and n.turns:
            other = Axis.OUTER if n.turns[k][0] is Axis.INNER else Axis.INNER
            n.turns[k] = (other, n.turns[k][1])
        elif kind == 2:
            axis = Axis.INNER if rng.random() < 0.5 else Axis.OUTER
            n.turns.insert(k, (axis, float(rng.choice(ANGLES))))
            n.weights.insert(k, float(np.mean(n.weights)))
        elif kind == 3 and len(n.turns) > 4:
            del n.turns[k]
            del n.weights[min(k, len(n.weights) - 1)]
        elif kind == 4 and len(n.turns) > 1:
            j = min(k + 1, len(n.turns) - 1)
            n.turns[k], n.turns[j] = n.turns[j], n.turns[k]
        elif kind == 5:
            w = np.asarray(n.weights) * np.exp(rng.normal(0.0, 0.6, len(n.weights)))
            n.weights = np.clip(w, 0.05, 20.0).tolist()
        elif kind == 6:
            n.cal_s = float(np.clip(n.cal_s + rng.normal(0.0, 25.0), MIN_COARSE_S + 20.0,
                                    budget_s - MIN_FINE_S))
        elif kind == 7:
            n.rate_deg_s = float(min(rate_max, rng.choice((15.0, 20.0, 25.0, 30.0, 40.0))))
            n.accel_deg_s2 = float(min(accel_max, rng.choice((15.0, 20.0, 25.0, 30.0, 40.0))))
        elif kind == 8:
            n.coarse_dwell += int(rng.choice((-1, 1)))
        else:
            n.fine_turns = int(rng.choice((2, 4, 6, 8, 10, 12)))
    return n


def _random(rng: np.random.Generator, budget_s: float, rate_max: float,
            accel_max: float) -> Design:
    m = int(rng.integers(8, 26))
    turns = [(Axis.INNER if rng.random() < 0.5 else Axis.OUTER, float(rng.choice(ANGLES)))
             for _ in range(m)]
    cal = float(rng.uniform(MIN_COARSE_S + 100.0, budget_s - MIN_FINE_S))
    return Design(turns, np.exp(rng.normal(0, 0.5, m + 2)).tolist(), cal,
                  min(rate_max, 25.0), min(accel_max, 25.0), int(rng.choice((4, 6, 8))),
                  fine_accel_deg_s2=min(accel_max, FINE_ACCEL_DEG_S2))


def score(d: Design, cfg: dict, budget_s: float, limits) -> float:
    try:
        path = build(d, budget_s)
        path.check(limits)
        res = predict(path, cfg)
    except (ValueError, ConfigError, PathLimitError):
        return math.inf
    d.result = res
    worst = res["bound"]["worst_normalised"]
    return float(worst) if worst is not None and math.isfinite(worst) else math.inf


def search(cfg: dict, budget_s: float, evaluations: int, seed: int,
           log=print) -> tuple[Design, list[float]]:
    """The best design found in ``evaluations`` candidates, each scored by the same
    covariance-only filter as `bench path check --covariance`."""
    limits = path_limits(cfg)
    rate_max = min(lim.max_rate_deg_s for lim in limits.values())
    accel_max = min(lim.max_accel_deg_s2 for lim in limits.values())
    rng = np.random.default_rng(seed)
    seed_design = builtin_design(cfg)
    seed_design.cal_s = min(seed_design.cal_s, budget_s - MIN_FINE_S)
    pool = [seed_design] + [_random(rng, budget_s, rate_max, accel_max) for _ in range(3)]
    history = []
    for d in pool:
        d.score = score(d, cfg, budget_s, limits)
        history.append(d.score)
    t0 = time.monotonic()
    while len(history) < evaluations:
        pool.sort(key=lambda x: x.score)
        parent = pool[min(int(rng.exponential(1.0)), len(pool) - 1)]
        child = _mutate(parent, rng, budget_s, rate_max, accel_max)
        child.score = score(child, cfg, budget_s, limits)
        history.append(child.score)
        pool = sorted(pool + [child], key=lambda x: x.score)[:6]
        if len(history) % 10 == 0:
            log(f"design: {len(history)}/{evaluations} candidates, best worst_normalised "
                f"{pool[0].score:.4f} ({time.monotonic() - t0:.0f} s)")
    return min(pool, key=lambda x: x.score), history


def default_report_file(out_file: str | FsPath) -> FsPath:
    """The report's default file: the path file's name with ``.md``."""
    return FsPath(out_file).with_suffix(".md")


def run(cfg: dict, budget_s: float, out_file: str, report_file: str | None,
        evaluations: int, seed: int) -> int:
    """Search, score the best again with its path as built, write the path file and report."""
    from procedures import self_calibration
    from procedures.path_design_report import write_report

    if budget_s < MIN_COARSE_S + MIN_FINE_S + 60.0:
        raise ConfigError(f"--budget-s {budget_s:g}: expected at least "
                          f"{MIN_COARSE_S + MIN_FINE_S + 60.0:g} s (coarse alignment, "
                          "calibration turns and fine alignment)")
    if evaluations < 4:
        raise ConfigError(f"--evaluations {evaluations}: expected at least 4")
    rate_hz = float(of(cfg).imu.rate_hz)
    if budget_s > max_duration_s(rate_hz):
        raise ConfigError(f"--budget-s {budget_s:g}: expected at most "
                          f"{max_duration_s(rate_hz):g} s, the longest path the covariance "
                          f"prediction runs at imu.rate_hz {rate_hz:g} ({MAX_SAMPLES:.0e} "
                          "samples, about a minute a candidate)")
    best, history = search(cfg, budget_s, evaluations, seed)
    if not math.isfinite(best.score):
        raise ConfigError(f"no path fits --budget-s {budget_s:g} within the table limits")
    path = build(best, budget_s, name=f"designed-{budget_s:g}s")
    designed = predict(path, cfg)
    given = of(cfg)  # the same run, self-calibration at its defaults (the built-in path)
    builtin_cfg = given.model_copy(update={"procedure": given.procedure.model_copy(
        update={"self_calibration": SelfCalibration()})})
    reference = predict(self_calibration.build_path(builtin_cfg), builtin_cfg)
    desc = (f"designed by bench path design --budget-s {budget_s:g}: {len(best.turns)} "
            f"calibration turns at {best.rate_deg_s:g} deg/s, calibration {best.cal_s:.1f} s, "
            f"worst_normalised {designed['bound']['worst_normalised']:.4f}")
    pathfile.write(path, out_file, desc, exclusive=True)
    report = report_file or str(default_report_file(out_file))
    write_report(report, out_file, path, designed, reference, history, given)
    b, r = designed["bound"], reference["bound"]
    lower = 100 * (1 - b["worst_normalised"] / r["worst_normalised"])
    print(f"wrote {out_file} ({path.duration_s:g} s) and {report}: worst_normalised "
          f"{b['worst_normalised']:.4f} ({b['worst_term']}) against the built-in "
          f"{r['worst_normalised']:.4f} ({r['worst_term']}, {reference['duration_s']:g} s): "
          f"{abs(lower):.1f} % {'lower' if lower >= 0 else 'higher'}")
    return EXIT_OK
