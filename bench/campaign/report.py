"""``bench campaign report DIR``: report.md and PNG plots from DIR/cases.parquet.

Per estimated term and attitude angle: mean, RMS, mean 1-sigma, RMS/sigma with its 95 %
chi-square interval, and histograms of the normalised errors (residual / 1-sigma, which
an honest filter makes standard normal). For compare campaigns: the improvement's median
and 5-95 % band, and against the noise floor when the legs include it. Every grid axis
against the attitude angles' RMS (and the improvement for compare).
"""

from __future__ import annotations

import json
import math
from pathlib import Path as FsPath
from typing import Any

from bench.campaign import stats
from bench.campaign.table import PARQUET, read_table
from bench.errors import ConfigError


def load_rows(out: FsPath) -> tuple[list[dict], list[str]]:
    """The campaign's rows and its override columns (those between seed and status)."""
    path = out / PARQUET
    if not path.is_file():
        raise ConfigError(f"{out} is not a campaign directory: expected {PARQUET} in it "
                          "(written by `bench campaign run`)")
    table = read_table(path)
    names = table.schema.names
    overrides = names[names.index("seed") + 1: names.index("status")]
    return table.to_pylist(), overrides


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _term_table(rows: list[dict], family: list[str]) -> tuple[list[str], dict]:
    lines = ["| term | unit | n | mean | RMS | mean 1-sigma | RMS/sigma | 95 % interval |",
             "|---|---|---|---|---|---|---|---|"]
    found = {}
    for term in family:
        st = stats.term_stats(rows, term)
        if st is None:
            continue
        found[term] = st
        unit, _ = stats.unit_of(term)
        lo, hi = st["interval_95"]
        lines.append(f"| {term} | {unit} | {st['n']} | {_fmt(st['mean'])} | "
                     f"{_fmt(st['rms'])} | {_fmt(st['mean_sigma'])} | "
                     f"{st['rms_over_sigma']:.2f} | {lo:.2f}-{hi:.2f} |")
    return lines, found


def _histograms(found: dict, png: FsPath, title: str) -> None:
    import numpy as np
    from matplotlib.figure import Figure

    n = len(found)
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(3.2 * cols, 2.4 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    x = np.linspace(-4, 4, 200)
    for ax, (term, st) in zip(axes.flat, found.items()):
        z = np.clip(st["normalised"], -4.5, 4.5)
        ax.hist(z, bins=np.linspace(-4.5, 4.5, 19), density=True, color="#4a78b5",
                alpha=0.8)
        ax.plot(x, np.exp(-x * x / 2) / math.sqrt(2 * math.pi), "k-", lw=1)
        ax.set_title(term.split(".", 1)[-1], fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(f"{title}: residual / 1-sigma (line: standard normal)", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=90)


def _axis_plot(rows: list[dict], axis: str, series: dict[str, list], png: FsPath,
               ylabel: str) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    for label, pts in series.items():
        if pts:
            ax.plot([p[0] for p in pts], [p[2] for p in pts], "o-", label=label)
    ax.set_xlabel(axis)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=90)


def _families(terms: list[str]) -> dict[str, list[str]]:
    """Terms grouped by the result group they belong to (prefix before the component)."""
    fam: dict[str, list[str]] = {}
    for t in terms:
        leaf = t.rsplit(".", 1)[-1]
        key = t if leaf in stats.ANGLE_SUFFIXES else t.rsplit(".", 1)[0]
        if leaf in stats.ANGLE_SUFFIXES:
            key = t.rsplit(".", 1)[0] + ".attitude"
        fam.setdefault(key, []).append(t)
    return fam


def _against_nominal(ok: list[dict], axes: list[str], nominal: FsPath) -> tuple[list, dict]:
    """Per term: the RMS pooled over the whole grid against the nominal campaign's RMS of
    the same term, and the largest RMS at any one grid axis value (the grid's other axes
    pooled there) with the filter's own 1-sigma there against its nominal one and the
    RMS/sigma there. The largest of k values each over n cases runs high by chance: the
    last column is the 95 % point of the largest RMS/sigma of k such values of an honest
    filter. An RMS that grows with its sigma is the grid point's physics (e.g. the
    gyrocompass heading as 1/cos(latitude)), not a failure of the filter."""
    nom_rows = stats.completed(load_rows(nominal)[0])
    lines = [f"## Against the nominal RMS ({nominal})", "",
             "| term | unit | nominal RMS | grid RMS / nominal | largest RMS | at | ratio | "
             "sigma there / nominal sigma | RMS/sigma there [95 %] | chance 95 % of the "
             "largest |", "|---|---|---|---|---|---|---|---|---|---|"]
    out: dict[str, Any] = {}
    for term in stats.terms(ok):
        nom, pooled = stats.term_stats(nom_rows, term), stats.term_stats(ok, term)
        if nom is None or pooled is None or not axes:
            continue
        cells = {a: stats.by_axis(ok, a, term) for a in axes}
        worst = max(((v, n, rms, a) for a in axes for v, n, rms in cells[a]),
                    key=lambda x: x[2])
        ratio = worst[2] / nom["rms"] if nom["rms"] > 0 else math.inf
        there = stats.term_stats([r for r in ok if r.get(worst[3]) == worst[0]], term)
        assert there is not None  # the worst value has residuals, so sigmas
        grows = there["mean_sigma"] / nom["mean_sigma"]
        lo, hi = there["interval_95"]
        chance = stats.largest_ratio_95(len(cells[worst[3]]), worst[1])
        grid = pooled["rms"] / nom["rms"] if nom["rms"] > 0 else math.inf
        out[term] = {"nominal_rms": nom["rms"], "grid_rms_over_nominal": grid,
                     "largest_rms": worst[2], "at": f"{worst[3]} = {worst[0]}",
                     "n": worst[1], "ratio": ratio, "sigma_ratio": grows,
                     "rms_over_sigma": there["rms_over_sigma"], "interval_95": [lo, hi],
                     "chance_95_largest": chance}
        lines.append(f"| {term} | {stats.unit_of(term)[0]} | {_fmt(nom['rms'])} | "
                     f"{grid:.2f} | {_fmt(worst[2])} | {worst[3]} = {worst[0]} "
                     f"(n {worst[1]}) | {ratio:.2f} | {grows:.2f} | "
                     f"{there['rms_over_sigma']:.2f} [{lo:.2f}-{hi:.2f}] | {chance:.2f} |")
    return lines + [""], out


def build_report(out: FsPath, nominal: FsPath | None = None) -> tuple[str, dict]:
    """report.md's text (plots written beside it) and the statistics as a dict."""
    rows, overrides = load_rows(out)
    ok = stats.completed(rows)
    failed = [r for r in rows if r.get("status") != "completed"]
    procedure = next((r.get("procedure") for r in rows if r.get("procedure")), "?")
    summary: dict[str, Any] = {"procedure": procedure, "cases": len(rows),
                               "completed": len(ok), "failed": len(failed)}
    walls, cpus = stats.column(ok, "wall_s"), stats.column(ok, "cpu_s")
    summary["median_wall_s"] = stats.percentiles(walls)[1]
    summary["median_cpu_s"] = stats.percentiles(cpus)[1]
    lines = [f"# Campaign {out.name}: {procedure}", "",
             f"{len(rows)} cases recorded: {len(ok)} completed, {len(failed)} failed. "
             f"Per case: median wall time {_fmt(summary['median_wall_s'])} s, median CPU "
             f"time {_fmt(summary['median_cpu_s'])} s (total {_fmt(sum(walls))} s of "
             "worker time).", ""]
    fixed = {k: rows[0].get(k) for k in overrides} if rows else {}
    axes = stats.grid_axes(rows, overrides)
    seeds = sorted({r["seed"] for r in rows})
    if seeds:
        lines += [f"Seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} distinct). Fixed overrides: "
                  + ", ".join(f"`{k} = {v}`" for k, v in fixed.items() if k not in axes)
                  + ".", ""]
    if failed:
        lines += ["## Failed cases", "", "| case | exit code | reason |", "|---|---|---|"]
        lines += [f"| {r['case_id']} | {r.get('exit_code')} | {r.get('reason')} |"
                  for r in failed[:30]]
        if len(failed) > 30:
            lines.append(f"| ... {len(failed) - 30} more | | |")
        lines.append("")
    summary["terms"] = {}
    for fam, family in _families(stats.terms(ok)).items():
        table, found = _term_table(ok, family)
        if not found:
            continue
        png = f"campaign_{fam.replace('.', '_')}.png"
        _histograms(found, out / png, fam)
        lines += [f"## {fam}", "", *table, "", f"![normalised errors]({png})", ""]
        summary["terms"].update({t: {k: v for k, v in st.items() if k != "normalised"}
                                 for t, st in found.items()})
    if procedure == "compare" and ok:
        cs = stats.compare_stats(ok)
        summary["compare"] = cs
        lines += ["## Navigation improvement (1 - |self-calibration| / |rotation-only|)", "",
                  "| figure | n | median | 5 % | 95 % | share of seeds meeting the paper |",
                  "|---|---|---|---|---|---|"]
        for key, st in cs.items():
            if isinstance(st, dict):
                share = next((f"{v:.0%} at >= {k.rsplit('_', 1)[-1]}" for k, v in st.items()
                              if k.startswith("fraction_")), "")
                lines.append(f"| {key} | {st['n']} | {_fmt(st['median'])} | "
                             f"{_fmt(st['p5'])} | {_fmt(st['p95'])} | {share} |")
        lines.append("")
    for axis in axes:
        angles = [t for t in stats.terms(ok) if t.rsplit(".", 1)[-1] in stats.ANGLE_SUFFIXES]
        series = {t.split(".", 1)[-1]: stats.by_axis(ok, axis, t) for t in angles}
        if procedure == "compare":
            series.update({f"improvement {a}": _imp_by_axis(ok, axis, a)
                           for a in ("north", "east")})
        png = f"campaign_axis_{axis.replace('.', '_')}.png"
        ylabel = "RMS residual, arcsec" if angles else "median improvement"
        _axis_plot(ok, axis, series, out / png, ylabel)
        lines += [f"## Against {axis}", "", f"![{axis}]({png})", ""]
        summary.setdefault("axes", {})[axis] = series
    if nominal is not None:
        extra, summary["against_nominal"] = _against_nominal(ok, axes, nominal)
        lines += extra
    return "\n".join(lines) + "\n", summary


def _imp_by_axis(rows: list[dict], axis: str, which: str) -> list[tuple]:
    groups: dict[Any, list[float]] = {}
    for r in rows:
        v = r.get(f"improvement.{which}")
        if isinstance(v, float):
            groups.setdefault(r.get(axis), []).append(v)
    return [(k, len(g), stats.percentiles(g)[1]) for k, g in sorted(groups.items())]


def write_campaign_report(out: FsPath, nominal: FsPath | None = None) -> FsPath:
    """Write out/report.md (and report.json, the same statistics for scripts)."""
    text, summary = build_report(out, nominal)
    (out / "report.md").write_text(text)
    (out / "report.json").write_text(json.dumps(summary, indent=1, default=str))
    return out / "report.md"
