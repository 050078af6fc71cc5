"""Time the observability analysis of the 615 s path; prints JSON medians (s)."""

from __future__ import annotations

import json

from _common import median_s

from bench.nav.observability import covariance_reduction, observability
from procedures.alignment_paths import rotation_alignment_path, self_calibration_path


def main() -> None:
    cal = self_calibration_path()
    base = rotation_alignment_path()
    out = {
        "svd_self_calibration_350s_median_s": median_s(
            lambda: observability(cal, phase="calibration")),
        "svd_rotation_alignment_600s_median_s": median_s(lambda: observability(base)),
        "covariance_self_calibration_350s_median_s": median_s(
            lambda: covariance_reduction(cal, phase="calibration")),
        "build_paths_median_s": median_s(lambda: (self_calibration_path(),
                                                   rotation_alignment_path())),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
