"""The statistics behind a campaign's claims, from the rows of cases.parquet.

For an estimated term over the completed cases: its residuals e_i (estimate - truth) and
1-sigma s_i. ``rms_over_sigma`` = RMS(e) / mean(s). If the filter is honest, n RMS^2 /
sigma^2 follows a chi-square law with n degrees of freedom, so the measured ratio r has
the 95 % confidence interval [r sqrt(n / chi2_0.975(n)), r sqrt(n / chi2_0.025(n))].
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

ARCSEC_PER_DEG = 3600.0
ANGLE_SUFFIXES = ("heading_deg", "pitch_deg", "roll_deg")
UNITS = (("_deg_h", "deg/h"), ("_ug", "ug"), ("_ppm", "ppm"), ("_arcsec", "arcsec"),
         ("_mps", "m/s"), ("_m", "m"))


def completed(rows: list[dict]) -> list[dict]:
    return [r for r in rows if r.get("status") == "completed"]


def terms(rows: list[dict]) -> list[str]:
    """The estimated terms (``calibration.gyro_scale_factor_ppm.x``, ``alignment.pitch_deg``,
    and a compare leg's) that have a residual and a sigma in some row, in column order."""
    out: list[str] = []
    for row in rows[:1] + rows[1:]:
        for k in row:
            if k.endswith(".residual"):
                base = k[: -len(".residual")]
                if f"{base}.sigma" in row and base not in out:
                    out.append(base)
    return out


def unit_of(term: str) -> tuple[str, float]:
    """The display unit of a term and the factor from its column's unit: the attitude
    angles in arcsec, the rest in their key's unit."""
    leaf = term.rsplit(".", 1)[-1]
    if leaf in ANGLE_SUFFIXES:
        return "arcsec", ARCSEC_PER_DEG
    group = term.split(".")[-2] if term.count(".") >= 2 else leaf
    for suffix, unit in UNITS:
        if group.endswith(suffix):
            return unit, 1.0
    return "", 1.0


def chi2_interval(ratio: float, n: int, level: float = 0.95) -> tuple[float, float]:
    """The confidence interval of an RMS/sigma ratio measured over n cases."""
    from scipy.stats import chi2

    a = (1.0 - level) / 2.0
    return (ratio * math.sqrt(n / chi2.ppf(1.0 - a, n)), ratio * math.sqrt(n / chi2.ppf(a, n)))


def largest_ratio_95(k: int, n: int) -> float:
    """The 95 % point of the largest of k RMS/sigma ratios, each over n honest cases:
    P(max <= x) = F(n x^2)^k with F the chi-square law of n degrees of freedom."""
    from scipy.stats import chi2

    return math.sqrt(chi2.ppf(0.95 ** (1.0 / max(k, 1)), max(n, 1)) / max(n, 1))


def term_stats(rows: list[dict], term: str) -> dict[str, Any] | None:
    """mean, RMS, mean 1-sigma, RMS/sigma and its interval, and the normalised errors."""
    _, k = unit_of(term)
    e, s = [], []
    for r in rows:
        er, sg = r.get(f"{term}.residual"), r.get(f"{term}.sigma")
        if er is not None and sg is not None and math.isfinite(er) and sg > 0:
            e.append(er * k)
            s.append(sg * k)
    if not e:
        return None
    e_a, s_a = np.asarray(e), np.asarray(s)
    rms = float(np.sqrt(np.mean(e_a ** 2)))
    mean_sigma = float(np.mean(s_a))
    ratio = rms / mean_sigma
    lo, hi = chi2_interval(ratio, len(e))
    return {"n": len(e), "mean": float(np.mean(e_a)), "rms": rms, "mean_sigma": mean_sigma,
            "rms_over_sigma": ratio, "interval_95": [lo, hi],
            "normalised": (e_a / s_a).tolist()}


def percentiles(values: list[float], qs: tuple[float, ...] = (5.0, 50.0, 95.0)) -> list[float]:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    return [float(np.percentile(a, q)) for q in qs] if a.size else [math.nan] * len(qs)


def column(rows: list[dict], key: str) -> list[float]:
    return [float(r[key]) for r in rows if isinstance(r.get(key), (int, float))
            and not isinstance(r.get(key), bool)]


def compare_stats(rows: list[dict]) -> dict[str, Any]:
    """For compare campaigns: the improvement's median and 5-95 % band, north and east; the
    fractions of seeds meeting the paper's lab figures; against the noise floor when the
    legs include it (ratio of the self-calibration leg's largest errors to the floor's)."""
    out: dict[str, Any] = {}
    n = len(rows)
    for axis in ("north", "east"):
        imp = column(rows, f"improvement.{axis}")
        p5, p50, p95 = percentiles(imp)
        need = 0.5 if axis == "north" else 0.8
        out[f"improvement_{axis}"] = {
            "n": len(imp), "median": p50, "p5": p5, "p95": p95,
            f"fraction_at_least_{need:g}": (sum(v >= need for v in imp) / len(imp))
            if imp else math.nan}
        floor = column(rows, f"improvement_at_noise_floor.{axis}")
        if floor:
            f5, f50, f95 = percentiles(floor)
            out[f"improvement_at_noise_floor_{axis}"] = {"n": len(floor), "median": f50,
                                                         "p5": f5, "p95": f95}
            key = f"navigation.max_abs_velocity_error_mps.{axis}"
            ratios = [r[f"self_calibration.{key}"] / r[f"noise_floor.{key}"] for r in rows
                      if isinstance(r.get(f"noise_floor.{key}"), float)
                      and r[f"noise_floor.{key}"] > 0
                      and isinstance(r.get(f"self_calibration.{key}"), float)]
            q5, q50, q95 = percentiles(ratios)
            out[f"self_over_floor_{axis}"] = {"n": len(ratios), "median": q50, "p5": q5,
                                              "p95": q95}
    out["cases"] = n
    return out


def grid_axes(rows: list[dict], override_keys: list[str]) -> list[str]:
    """The overrides that take more than one value over the rows: the grid's axes."""
    return [k for k in override_keys
            if len({r.get(k) for r in rows}) > 1]


def by_axis(rows: list[dict], axis: str, term: str) -> list[tuple[Any, int, float]]:
    """(axis value, n, RMS of the term's residual in its display unit) per axis value,
    the other axes pooled."""
    _, k = unit_of(term)
    groups: dict[Any, list[float]] = {}
    for r in rows:
        e = r.get(f"{term}.residual")
        if e is not None and math.isfinite(e):
            groups.setdefault(r.get(axis), []).append(e * k)
    return [(v, len(g), float(np.sqrt(np.mean(np.square(g)))))
            for v, g in sorted(groups.items(), key=lambda kv: kv[0])]
