"""The report of ``bench path design``: the designed path against the built-in one,
term by term (predicted 1-sigma and its Table 7 ratio), attitude and observability."""

from __future__ import annotations

from pathlib import Path as FsPath

from bench.nav import observability as obs
from bench.path import Path
from bench.settings import Settings


def comparison_rows(designed: dict, reference: dict) -> list[tuple[str, float, float]]:
    """(term, built-in sigma, designed sigma) for every calibrated term and angle."""
    rows = [(k, reference["bound"]["terms"][k], v)
            for k, v in designed["bound"]["terms"].items()]
    rows += [(f"alignment.{k}", reference["attitude"][k], v)
             for k, v in designed["attitude"].items()]
    return rows


def write_report(report: str, out_file: str, path: Path, designed: dict, reference: dict,
                 history: list[float], settings: Settings) -> None:
    scenario = settings.sim.scenario
    b, r = designed["bound"], reference["bound"]
    lines = [f"# Designed path `{out_file}`", "",
             f"Scenario `{scenario}`; {len(history)} candidates scored. The figures are the "
             "chain's filter, covariance only (`bench path check FILE --covariance`): "
             "calibrated terms at the end of the calibration, attitude at the end.", "",
             f"| | built-in ({reference['duration_s']:g} s) | designed "
             f"({designed['duration_s']:g} s) |", "|---|---|---|",
             f"| worst_normalised | {r['worst_normalised']:.4f} ({r['worst_term']}) | "
             f"{b['worst_normalised']:.4f} ({b['worst_term']}) |",
             f"| calibration ends at | {reference.get('calibration_end_s', 0):g} s | "
             f"{designed.get('calibration_end_s', 0):g} s |",
             f"| change of worst_normalised | | "
             f"{100 * (b['worst_normalised'] / r['worst_normalised'] - 1):+.1f} % |", "",
             "| term | built-in 1-sigma | /bound | designed 1-sigma | /bound | change |",
             "|---|---|---|---|---|---|"]
    for key, ref, des in comparison_rows(designed, reference):
        bound = b["normalised"].get(key)
        rb = r["normalised"].get(key)
        lines.append(f"| {key} | {ref:.4f} | {'' if rb is None else f'{rb:.3f}'} | "
                     f"{des:.4f} | {'' if bound is None else f'{bound:.3f}'} | "
                     f"{100 * (des / ref - 1):+.1f} % |")
    lat = settings.site.latitude_deg
    deg = obs.observability(path, latitude_deg=lat, phase="calibration")
    lines += ["", "Phases: " + ", ".join(f"{n} {a:g}-{b_:g} s" for a, b_, n in path.phases),
              "", "SVD observability (PWCS) of the designed calibration phase: "
              + ", ".join(f"{k} {v:.3f}" for k, v in deg.items() if k in
                          obs.CALIBRATED_PARAMETERS), "",
              "Reproduce: `bench path check " + out_file + f" --covariance --scenario "
              f"{scenario}`; run it: `bench run self-calibration --sim --set "
              f"sim.scenario={scenario} --set procedure.self-calibration.path_file="
              f"{out_file}`", ""]
    FsPath(report).write_text("\n".join(lines), encoding="utf-8")
