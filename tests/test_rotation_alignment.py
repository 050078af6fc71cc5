"""The 600 s baseline rotation alignment, beside the self-calibration chain (Table 5)."""

from __future__ import annotations

import numpy as np
import pytest
from chain_sim import resolved_cfg, run_path

from bench.nav.attitude import euler_difference_arcsec
from procedures import rotation_alignment as ra
from procedures import self_calibration as sc


def _errors(module, cfg):
    batch, world, c_rn = run_path(cfg, module.build_path(cfg))
    chain = module.make_chain(cfg)
    chain.feed(batch)
    res = chain.result()
    return res, np.abs(euler_difference_arcsec(chain.c_rn(), c_rn[-1]))


def test_baseline_is_worse_than_self_calibration():
    cfg = resolved_cfg("paper")
    res, err = _errors(ra, cfg)
    assert "calibration" not in res and "alignment" in res
    assert abs(res["alignment"]["coarse_heading_deg"] - 1.0) < 1.0
    _, err_sc = _errors(sc, cfg)
    # uncalibrated scale factors and misalignments leave arcsec-level errors (paper
    # Table 5: heading 6.6" against 0.48"); self-calibration removes them
    assert err[0] > 5.0
    assert err[0] > 10 * err_sc[0]
    assert np.all(err_sc < err)
    # the baseline still aligns: within an arcminute
    assert np.all(err < 120.0)


def test_baseline_interface():
    assert ra.NAME == "rotation-alignment"
    assert ra.build_path({}).duration_s == pytest.approx(600.0)
