"""``bench path``: rotation paths as files: export, check (limits, observability, the
covariance bound), plot and design (docs/path-files.md)."""

from __future__ import annotations

import argparse
from pathlib import Path as FsPath
from typing import TYPE_CHECKING

from bench.commands.arg_types import path_name
from bench.errors import EXIT_OK, ConfigError
from bench.run_record import check_out_file

if TYPE_CHECKING:  # the settings schema only when a command runs, not for --help
    from bench.settings import Config


def _config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="TOML configuration (table limits, "
                                                    "site, filter settings)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key")


def register(subparsers) -> None:
    p = subparsers.add_parser("path", help="export, check, plot and design rotation paths",
                              description="Rotation paths as TOML files "
                                          "(docs/path-files.md).")
    sub = p.add_subparsers(dest="path_command", metavar="SUBCOMMAND")
    from procedures.paths import BUILTINS  # light: names and descriptions only

    e = sub.add_parser("export", help="write a built-in path as a path file",
                       description="Write a built-in path (under the configuration's path "
                                   "settings) as a path file.")
    e.add_argument("name", help=f"one of {', '.join(BUILTINS)}")
    e.add_argument("--out", required=True, metavar="FILE", type=path_name,
                   help="path file to write: a new file (an existing one is refused)")
    _config_args(e)
    e.set_defaults(func=run_export)

    c = sub.add_parser("check", help="validate a path file, print its duration, "
                                     "observability and (optionally) its covariance bound",
                       description="Validate a path file against the configured table "
                                   "limits and travel (exit 2 naming the step), print its "
                                   "duration and PWCS observability table; --covariance adds "
                                   "the filter's predicted 1-sigma (covariance only).")
    c.add_argument("file", help="path file")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.add_argument("--covariance", action="store_true",
                   help="predicted 1-sigma of every calibrated term and the attitude")
    c.add_argument("--scenario", default=None,
                   help="noise model of this simulated scenario (paper, realistic, "
                        "disturbed, lab); default: the configuration's filter settings")
    _config_args(c)
    c.set_defaults(func=run_check)

    pl = sub.add_parser("plot", help="draw a path file's angle against time (PNG)")
    pl.add_argument("file", help="path file")
    pl.add_argument("--out", default=None, metavar="PNG", type=path_name,
                    help="image to write, replaced if it exists (default: the file name "
                         "with .png; a name without a suffix gets .png)")
    pl.set_defaults(func=run_plot)

    d = sub.add_parser("design", help="search for a path with a lower covariance bound",
                       description="Search self-calibration paths within the table limits "
                                   "and the time budget for the lowest Table 7 bound "
                                   "(worst_normalised); write the path file and a report "
                                   "against the built-in path.")
    d.add_argument("--budget-s", type=float, required=True, metavar="S",
                   help="total path duration, s")
    d.add_argument("--scenario", default="realistic", help="noise model (default realistic)")
    d.add_argument("--out", type=path_name, required=True, metavar="FILE",
                   help="path file to write: a new file (an existing one is refused)")
    d.add_argument("--report", default=None, metavar="FILE", type=path_name,
                   help="report to write, replaced if it exists (default: FILE with .md)")
    d.add_argument("--evaluations", type=int, default=60, metavar="N",
                   help="candidate paths to score (default 60, about 1-2 s each)")
    d.add_argument("--seed", type=int, default=1, help="seed of the search (default 1)")
    _config_args(d)
    d.set_defaults(func=run_design)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def load_cfg(args: argparse.Namespace, scenario: str | None = None) -> Config:
    from bench.settings import load_config

    sets = list(args.sets)
    if scenario:
        sets.append(f"sim.scenario={scenario}")
    return load_config(args.config, sets, sim=bool(scenario))


def run_export(args: argparse.Namespace) -> int:
    from bench import pathfile
    from procedures.paths import BUILTINS, generate

    check_out_file(FsPath(args.out), "a new path file", replace=False)
    path = generate(args.name, load_cfg(args))
    pathfile.write(path, args.out, BUILTINS[args.name][2], exclusive=True)
    print(f"wrote {args.out}: path {path.name!r}, {path.duration_s:g} s, "
          f"{len(path.steps)} moves")
    return EXIT_OK


def check_report(file: str, cfg: Config, covariance: bool) -> dict:
    """Validate the file against cfg's table; duration, observability, bound."""
    from bench import pathfile
    from bench.nav import observability as obs
    from bench.settings import of
    from bench.table_limits import path_limits

    pf = pathfile.load(file)
    pf.check(path_limits(cfg))
    path = pf.path
    phases = [name for _, _, name in path.phases]
    phase = "calibration" if "calibration" in phases else None
    lat = of(cfg).site.latitude_deg
    a, b = next(((a, b) for a, b, n in path.phases if n == phase), (0.0, path.duration_s))
    out: dict = {"name": path.name, "duration_s": float(path.duration_s),
                 "moves": len(path.steps),
                 "phases": [{"name": n, "start_s": a, "end_s": b} for a, b, n in path.phases],
                 "observability_span": phase or "whole path",
                 "observability_segments": obs.segment_count(b - a, 1.0),
                 "observability": obs.observability(path, latitude_deg=lat, phase=phase),
                 "bound": None}
    if covariance:
        from procedures.path_bound import predict

        pred = predict(path, cfg)
        out["bound"] = {k: pred["bound"][k] for k in ("terms", "worst_normalised",
                                                      "worst_term", "normalised", "bounds")}
        out["attitude_sigma"] = pred["attitude"]
        out["calibration_sigma"] = pred.get("calibration")
        out["filter"] = pred["filter"]
    return out


def run_check(args: argparse.Namespace) -> int:
    import json

    from bench.nav import observability as obs

    rep = check_report(args.file, load_cfg(args, args.scenario), args.covariance)
    if args.json:
        print(json.dumps(rep, indent=2))
        return EXIT_OK
    print(f"path {rep['name']!r}: {rep['duration_s']:g} s, {rep['moves']} moves, within "
          "the table limits and travel")
    for ph in rep["phases"]:
        print(f"  phase {ph['name']!r}: {ph['start_s']:g}-{ph['end_s']:g} s")
    m = rep["observability_segments"]
    span_s = next((p["end_s"] - p["start_s"] for p in rep["phases"]
                   if p["name"] == rep["observability_span"]), rep["duration_s"])
    coarse = f" (in {m} segments of {span_s / m:.4g} s: at most {obs.MAX_SEGMENTS})" \
        if m == obs.MAX_SEGMENTS else ""
    print(f"SVD observability (PWCS), {rep['observability_span']}{coarse}:")
    for name, degree in rep["observability"].items():
        paper = obs.PAPER_TABLE1.get(name)
        print(f"  {name:<8} {degree:7.3f}" + (f"   paper {paper:.3f}" if paper else ""))
    if rep["bound"] is not None:
        b = rep["bound"]
        print(f"predicted 1-sigma ({rep['filter']} filter, covariance only; calibrated "
              "terms at the end of the calibration, attitude at the end):")
        for key, sig in b["terms"].items():
            print(f"  {key:<32} {sig:8.4f}   sigma/bound {b['normalised'][key]:.3f}")
        for key, sig in rep["attitude_sigma"].items():
            print(f"  {key:<32} {sig:8.4f}")
        if b["worst_normalised"] is not None:
            print(f"worst_normalised {b['worst_normalised']:.4f} ({b['worst_term']})")
    return EXIT_OK


def plot_file(out: FsPath) -> FsPath:
    """The image file a plot to ``out`` writes: ``out`` itself when its suffix is an
    image format matplotlib writes, ``out`` + ``.png`` without a suffix (as matplotlib
    saves it); an unknown suffix is refused (exit 2)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not out.suffix:
        return out.with_name(out.name + ".png")
    kinds = sorted(set(FigureCanvasAgg.get_supported_filetypes()) - {"pgf"})  # needs LaTeX
    if out.suffix.lower().lstrip(".") not in kinds:
        raise ConfigError(f"--out {out}: '{out.suffix}' is not an image format; expected "
                          f"a .png file (or one of {', '.join('.' + k for k in kinds)})")
    return out


def run_plot(args: argparse.Namespace) -> int:
    from bench import pathfile
    from bench.plots import plot_path

    pf = pathfile.load(args.file)
    given = FsPath(args.out) if args.out is not None else FsPath(args.file).with_suffix(".png")
    expected = "an image file to write"
    check_out_file(given, expected, replace=True)  # a directory: refused, as path export
    out = plot_file(given)
    if out != given:
        check_out_file(out, expected, replace=True)
    if out.resolve() == FsPath(args.file).resolve():  # a path file named *.png
        raise ConfigError(f"--out {out}: is the path file being plotted (it is not "
                          "overwritten); expected another image file to write")
    try:
        plot_path(out, pf.path)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write it ({exc.strerror or exc})") from None
    print(f"wrote {out}")
    return EXIT_OK


def run_design(args: argparse.Namespace) -> int:
    from procedures import path_design

    if not (args.budget_s > 0):
        raise ConfigError(f"--budget-s {args.budget_s:g}: expected a duration > 0 s")
    # both destinations before the search, which takes minutes: a path file is never
    # overwritten (as path export), a report is replaced (as path plot)
    out = FsPath(args.out)
    report = FsPath(args.report) if args.report is not None \
        else path_design.default_report_file(out)
    check_out_file(out, "a new path file", replace=False)
    check_out_file(report, "a report file to write", replace=True,
                   option="--report" if args.report is not None else "--out")
    if report.resolve() == out.resolve():
        raise ConfigError(f"--report {report}: the same file as --out; expected another "
                          "file for the report (--report FILE)")
    if args.config is not None and report.resolve() == FsPath(args.config).resolve():
        raise ConfigError(f"--report {report}: is the --config file this design reads (it "
                          "is not overwritten); expected another file for the report")
    if report.suffix.lower() == ".toml" and report.exists():
        raise ConfigError(f"--report {report}: an existing .toml file (a path file or a "
                          "config is not overwritten by a report); expected a .md file")
    return path_design.run(load_cfg(args, args.scenario), args.budget_s, str(out),
                           str(report), args.evaluations, args.seed)
