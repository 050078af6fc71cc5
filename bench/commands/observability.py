"""``bench observability <path>``: the SVD observability table of a rotation path."""

from __future__ import annotations

import argparse

from bench.errors import EXIT_OK, ConfigError

PATH_NAMES = ("self-calibration", "rotation-alignment")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "observability", help="print the SVD observability table of a rotation path",
        description="PWCS SVD observability of a rotation path (paper Table 1 beside ours).")
    p.add_argument("path", help=f"the path: one of {', '.join(PATH_NAMES)}")
    p.add_argument("--json", action="store_true", help="print {state: degree} as JSON")
    p.add_argument("--latitude", type=float, default=39.9, metavar="DEG",
                   help="site latitude, deg (default 39.9)")
    p.add_argument("--phase", default=None,
                   help="analyse one phase of the path (default: 'calibration' when the "
                        "path has it, else the whole path)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json
    import math

    from bench.nav import observability as obs
    from procedures.alignment_paths import PATHS

    if args.path not in PATHS:
        raise ConfigError(f"unknown path {args.path!r}, expected one of {sorted(PATHS)}")
    if not (math.isfinite(args.latitude) and -89.0 <= args.latitude <= 89.0):
        raise ConfigError(f"--latitude {args.latitude:g}: expected a latitude in "
                          f"[-89, 89] deg")
    path = PATHS[args.path]()
    phases = [name for _, _, name in path.phases]
    phase = args.phase or ("calibration" if "calibration" in phases else None)
    if phase is not None and phase not in phases:
        raise ConfigError(f"--phase {phase!r}: path {args.path!r} has phases {phases}")
    degrees = obs.observability(path, latitude_deg=args.latitude, phase=phase)
    if args.json:
        print(json.dumps(degrees, indent=2))
        return EXIT_OK
    ratio = obs.covariance_reduction(path, latitude_deg=args.latitude, phase=phase)
    span = next(((a, b) for a, b, name in path.phases if name == phase), (0.0, path.duration_s))
    print(f"SVD observability (PWCS) of path {args.path!r}, "
          f"{phase or 'whole path'} {span[0]:g}-{span[1]:g} s, latitude {args.latitude:g} deg")
    print(f"{'state':<8} {'ours':>7} {'paper':>7} {'sigma_end/sigma_0':>18}")
    for name, degree in degrees.items():
        paper = obs.PAPER_TABLE1.get(name)
        paper_s = f"{paper:7.3f}" if paper is not None else f"{'-':>7}"
        flag = "  (calibrated)" if name in obs.CALIBRATED_PARAMETERS else ""
        print(f"{name:<8} {degree:7.3f} {paper_s} {ratio[name]:18.4f}{flag}")
    weakest = min(obs.CALIBRATED_PARAMETERS, key=degrees.__getitem__)
    print(f"weakest calibrated parameter: {weakest} {degrees[weakest]:.3f} "
          f"(paper's weakest: dKgzx {obs.PAPER_TABLE1['dKgzx']:.3f})")
    print("ours: degree of the dominant singular value, states scaled by a-priori sizes; "
          "sigma_end/sigma_0: a zero-velocity Kalman covariance run over the same span "
          "(1 mm/s per s), a cross-check")
    return EXIT_OK
