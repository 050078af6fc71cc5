"""PNG figures for report.md (matplotlib Figures without pyplot: no global figure state,
so a worker that writes thousands of reports keeps its memory): what a person looks at
first.

Accepted history shapes (a dict label -> history, from the chains' ``history()``):
- navigation: ``{"time_s": (m,), "vel_err_n_mps": (m, 3) N-U-E, "pos_err_m": (m,)}``;
  all navigation histories go on one velocity-error figure (paper Figs. 3-6), so the
  two alignments of ``compare`` sit side by side on the same axes.
- filter convergence: ``{"time_s": (m,), "estimates": {name: (m,)}, "sigma": {name:
  (m,)}, "truth": {name: float}, "units": {name: str}}``; one figure per history, one
  panel per group of states, estimate with its 3-sigma band (paper Fig. 2).
- the rotation path: a bench.path.Path, angle against time per axis.
"""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import Any

import numpy as np
from matplotlib.figure import Figure

# fixed margins, in inches: a layout engine (tight or constrained) draws every figure
# once more to measure its text, which costs about as much as the figure itself
LEFT_IN, RIGHT_IN, BOTTOM_IN, TOP_IN = 0.9, 0.25, 0.6, 0.5

NUE = ("north", "up", "east")
COLOURS = {"self_calibration": "tab:blue", "rotation_alignment": "tab:red",
           "noise_floor": "tab:gray", "truth_alignment": "tab:gray"}


def plot_velocity_errors(out_png: FsPath, navs: dict[str, dict]) -> FsPath:
    """North and east velocity error against time, one line per alignment."""
    fig = Figure(figsize=(9, 6))
    axes = fig.subplots(2, 1, sharex=True)
    for label, h in navs.items():
        t_h = np.asarray(h["time_s"], float) / 3600.0
        v = np.asarray(h["vel_err_n_mps"], float)
        colour = COLOURS.get(label)
        for ax, col, name in ((axes[0], 0, "north"), (axes[1], 2, "east")):
            ax.plot(t_h, v[:, col], label=label.replace("_", " "), color=colour, lw=1.2)
            ax.set_ylabel(f"{name} velocity error, m/s")
    for ax in axes:
        # powers of ten apart, above the axis: tick labels narrow enough for the margin
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
        ax.grid(True, alpha=0.3)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.legend(loc="upper left")  # not "best": it searches every vertex and band
    axes[1].set_xlabel("time, h")
    fig.suptitle("Velocity error during 16-position modulated navigation")
    _save(fig, out_png, hspace=0.08)
    return out_png


def _save(fig: Figure, out_png: FsPath, hspace: float = 0.2) -> None:
    """Fixed margins (the same in inches whatever the figure's size), then the PNG;
    ``hspace``: the gap between stacked panels, as a fraction of a panel's height."""
    width_in, height_in = fig.get_size_inches()
    fig.subplots_adjust(left=LEFT_IN / width_in, right=1.0 - RIGHT_IN / width_in,
                        bottom=BOTTOM_IN / height_in, top=1.0 - TOP_IN / height_in,
                        hspace=hspace)
    fig.savefig(out_png, dpi=90)


def _groups(names: list[str], units: dict[str, str]) -> dict[str, list[str]]:
    groups: dict[str, list[str]] = {}
    for n in names:
        groups.setdefault(units.get(n, n.split("_")[0]), []).append(n)
    return groups


def plot_convergence(out_png: FsPath, label: str, h: dict) -> FsPath:
    """Each estimate against time with its +-3 sigma band and the truth (dashed)."""
    t = np.asarray(h["time_s"], float)
    est, sig = h["estimates"], h.get("sigma", {})
    truth, units = h.get("truth", {}), h.get("units", {})
    groups = _groups(list(est), units)
    fig = Figure(figsize=(9, 2.6 * len(groups)))
    axes = fig.subplots(len(groups), 1, sharex=True, squeeze=False)
    for ax, (unit, names) in zip(axes[:, 0], groups.items()):
        for k, n in enumerate(names):
            colour = f"C{k % 10}"
            e = np.asarray(est[n], float)
            ax.plot(t, e, color=colour, lw=1.2, label=n)
            if n in sig:
                s3 = 3.0 * np.asarray(sig[n], float)
                ax.fill_between(t, e - s3, e + s3, color=colour, alpha=0.15, lw=0)
            if n in truth:
                ax.axhline(float(truth[n]), color=colour, ls="--", lw=0.8)
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel(h.get("xlabel", "time, s"))
    fig.suptitle(f"Filter convergence with 3-sigma bands ({label.replace('_', ' ')}); "
                 "dashed: truth")
    _save(fig, out_png, hspace=0.12)
    return out_png


def plot_path(out_png: FsPath, path: Any, samples: int = 4000) -> FsPath:
    """Inner and outer gimbal angle against time, from the path's ideal profile."""
    t = np.linspace(0.0, float(path.duration_s), samples)
    inner, outer = path.angles_deg(t)
    fig = Figure(figsize=(9, 3.5))
    ax = fig.subplots()
    ax.plot(t, inner, label="inner (azimuth), deg", color="tab:green", lw=1.2)
    ax.plot(t, outer, label="outer, deg", color="tab:purple", lw=1.2)
    for start, _end, name in getattr(path, "phases", []):
        ax.axvline(start, color="k", lw=0.5, ls=":")
        ax.annotate(name, (start, ax.get_ylim()[1]), fontsize=7, va="top")
    ax.set_xlabel("time, s")
    ax.set_ylabel("angle, deg")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"Rotation path {path.name!r}: angle against time per axis")
    _save(fig, out_png)
    return out_png


def make_figures(out_dir: FsPath, result: dict, histories: dict,
                 path: Any = None) -> list[tuple[str, str]]:
    """Draw every figure the data allows; return (title, file name) pairs."""
    out_dir = FsPath(out_dir)
    figures: list[tuple[str, str]] = []
    navs = {k: h for k, h in histories.items()
            if isinstance(h, dict) and "vel_err_n_mps" in h and len(h["time_s"])}
    if navs:
        plot_velocity_errors(out_dir / "velocity_error.png", navs)
        figures.append(("Velocity error against time", "velocity_error.png"))
    for label, h in histories.items():
        if isinstance(h, dict) and h.get("estimates") and len(h.get("time_s", [])):
            name = f"convergence_{label}.png"
            plot_convergence(out_dir / name, label, h)
            figures.append((f"Filter convergence ({label.replace('_', ' ')})", name))
    if path is not None:
        plot_path(out_dir / "rotation_path.png", path)
        figures.append(("Rotation path", "rotation_path.png"))
    return figures
