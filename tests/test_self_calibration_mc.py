"""Honest filters and robustness of the self-calibration chain, over seeds and sites.

Honesty: over a handful of seeds, the RMS of (estimate - World truth) against the mean
filter 1-sigma, per calibrated parameter and attitude angle; an honest filter has
RMS/sigma near 1. With n seeds the RMS of n unit normals lies within 0.5..1.6 with
probability ~0.99 for n = 6, so the bounds are loose by construction, yet a filter whose
sigma is a factor 3 too small (a swaying base's velocity taken as white noise) fails.
The truth for the drift and the accelerometer bias is the World's constant value plus
its Gauss-Markov part at the end of the calibration (bench/simulate.py).

Attitude honesty through the fine alignment: the pitch and roll errors against the
World's true attitude, normalised by the filter's 1-sigma, every 10 s of the fine
alignment after its first 50 s: the fine filter carries the calibrated scale factors and
misalignments as consider states, without which its pitch sigma is too small.

Robustness: true heading anywhere in 0-360 deg (incl. 90/180/270), latitude
0-60 deg: coarse alignment within 1 deg of heading, final attitude and calibration within
2x the nominal (paper-scenario) targets.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from _shared import shared_json

from bench import simulate
from bench.nav.attitude import euler_difference_arcsec
from bench.simulate import chain_errors, mc_table, resolved_cfg, run_path
from procedures import self_calibration as sc
from procedures.paper import TABLE4, TABLE5_ARCSEC

pytestmark = pytest.mark.slow  # end-to-end procedure runs: the full tier

SEEDS = range(1, 7)


def _chain_run(cfg: dict, tilt: bool, every_s: float = 10.0) -> list:
    """``chain_errors(sc, cfg)`` as ``[error, 1-sigma, tilt]``. With ``tilt`` its chain is
    fed in ``every_s`` blocks, and ``tilt`` is the (pitch, roll) error / 1-sigma at each
    block end of the fine alignment after its first 50 s (else empty)."""
    if not tilt:
        return [*chain_errors(sc, cfg), []]
    path = sc.build_path(cfg)
    switch_s = next(end for _, end, ph in path.phases if ph == "calibration")
    _, _, c_rn = run_path(cfg, path)  # the true attitude at each sample end
    out: list[list[float]] = []

    class Blocks:
        """The chain chain_errors feeds, fed in blocks, noting the tilt errors."""

        def __init__(self, chain) -> None:
            self.chain = chain

        def __getattr__(self, name: str):
            return getattr(self.chain, name)

        def feed(self, batch) -> None:
            chain, step = self.chain, int(round(every_s * batch.rate_hz))
            for k in range(0, len(batch.index), step):
                sl = slice(k, min(len(batch.index), k + step))
                chain.feed(type(batch)(batch.index[sl], batch.dtheta_rad[sl],
                                       batch.dv_mps[sl], batch.status[sl], batch.counter[sl],
                                       batch.temperature_c[sl], batch.rate_hz))
                if chain.phase == "fine-alignment" and sl.stop / batch.rate_hz >= switch_s + 50.0:
                    err = euler_difference_arcsec(chain.c_rn(), c_rn[sl.stop - 1])
                    out.append((np.asarray(err[1:]) / chain.euler_sigma_arcsec()[1:]).tolist())

    blocks = SimpleNamespace(build_path=sc.build_path,
                             make_chain=lambda c: Blocks(sc.make_chain(c)))
    return [*chain_errors(blocks, cfg), out]


@pytest.fixture(scope="session")
def seed_run(tmp_path_factory):
    """One run of the self-calibration chain on the World for a config (``_chain_run``),
    made once per session by whichever test or xdist worker asks first: the 16-seed
    scale-factor test and the 6-seed honesty test on `realistic` share seeds 1-6, the
    tilt test and the honesty test on `disturbed` all six. A chain's result does not
    depend on how its samples are cut (bit for bit, test_self_calibration.py), the chain
    is deterministic for a config, and JSON round-trips every float exactly: each test
    sees the very numbers it would have computed itself."""
    def run(cfg: dict, tilt: bool = False):
        err, sig, z = shared_json(tmp_path_factory, ["self-calibration run", cfg, tilt],
                                  lambda: _chain_run(cfg, tilt))
        return err, sig, np.array(z)
    return run


@pytest.mark.parametrize("scenario", ["realistic", "disturbed"])
def test_filter_sigma_is_honest_over_seeds(scenario, monkeypatch, seed_run):
    # mc_table's own runs, taken from the session's shared ones (on `disturbed`: the tilt
    # test's, fed in blocks)
    def shared(module, cfg):
        assert module is sc
        return seed_run(cfg, tilt=scenario == "disturbed")[:2]

    monkeypatch.setattr(simulate, "chain_errors", shared)
    table = mc_table(sc, scenario, SEEDS)
    ratios = {k: v["rms_over_sigma"] for k, v in table.items()}
    assert len(ratios) == 21 + 3  # 21 calibrated parameters, 3 attitude angles
    bad = {k: round(r, 2) for k, r in ratios.items() if not 0.4 <= r <= 2.2}
    assert not bad, bad
    # the filter learned something: every calibrated sigma far below its prior
    for k, v in table.items():
        if k.startswith("gyro_scale_factor"):
            assert v["mean_sigma"] < 3.0, (k, v)       # prior 300 ppm
        if k.startswith("gyro_misalignment"):
            assert v["mean_sigma"] < 2.0, (k, v)       # prior 60"


def test_scale_factor_sigma_is_not_over_confident_over_16_seeds(seed_run):
    # The forward pass reads the samples of [0, t_s] the reverse pass has already used;
    # with the reverse pass's covariance carried over, their information counted twice
    # and the gyro scale factors' 1-sigma was too small (RMS/sigma 1.45 on these seeds,
    # 1.27-1.55 per axis over 100). Pooled normalised errors of the three axes over 16
    # seeds: an honest sigma keeps their RMS inside the chi-square 1 %-99 % points of
    # 48 unit normals (about 0.74-1.24; the axes are correlated, so the range is loose).
    from scipy.stats import chi2

    # seeds 1-6 are the honesty test's (seed_run); taken from 16 down, so that when both
    # tests run at once on two workers they meet in the middle instead of one waiting for
    # the other seed after seed
    runs = {seed: seed_run(resolved_cfg("realistic", sim={"seed": seed}))
            for seed in range(16, 0, -1)}
    z = []
    for seed in range(1, 17):
        err, sig, _ = runs[seed]
        z += [err[k] / sig[k] for k in err if k.startswith("gyro_scale_factor_ppm.")]
    n = len(z)
    assert n == 48
    ratio = float(np.sqrt(np.mean(np.square(z))))
    lo, hi = (float(np.sqrt(chi2.ppf(q, n) / n)) for q in (0.01, 0.99))
    assert lo <= ratio <= hi, (ratio, lo, hi)


def test_tilt_sigma_is_honest_through_the_fine_alignment(seed_run):
    # (pitch, roll) error / 1-sigma every 10 s of the fine alignment after its first 50 s;
    # the seeds taken from the last down, as the 16-seed test does (the honesty test on
    # `disturbed` shares them)
    runs = {s: seed_run(resolved_cfg("disturbed", sim={"seed": s}), tilt=True)
            for s in reversed(SEEDS)}
    z = np.concatenate([runs[s][2] for s in SEEDS])
    assert z.shape[0] >= 6 * 15
    ratio = np.sqrt(np.mean(z**2, axis=0))       # pitch, roll
    assert np.all((0.5 <= ratio) & (ratio <= 1.5)), ratio


@pytest.mark.parametrize("heading_deg,lat_deg", [(0.0, 39.9), (90.0, 20.0), (180.0, 60.0),
                                                 (270.0, 0.0), (45.0, 50.0)])
def test_any_heading_and_latitude(heading_deg, lat_deg):
    cfg = resolved_cfg("paper", site={"latitude_deg": lat_deg},
                       sim={"attitude": {"heading_deg": heading_deg}})
    err, _ = chain_errors(sc, cfg)
    for angle, limit in TABLE5_ARCSEC.items():
        assert abs(err[f"alignment.{angle}"]) <= 2 * limit, (angle, err[f"alignment.{angle}"])
    for group, limit in TABLE4.items():
        worst = max(abs(v) for k, v in err.items() if k.startswith(group + "."))
        assert worst <= 2 * limit, (group, worst)


@pytest.mark.parametrize("heading_deg", [90.0, 180.0, 270.0])
def test_coarse_heading_within_a_degree(heading_deg):
    cfg = resolved_cfg("disturbed", sim={"attitude": {"heading_deg": heading_deg}})
    chain = sc.make_chain(cfg)
    batch, _, _ = run_path(cfg, sc.build_path(cfg))
    n = int(chain.n_coarse) + 200
    chain.feed(type(batch)(batch.index[:n], batch.dtheta_rad[:n], batch.dv_mps[:n],
                           batch.status[:n], batch.counter[:n], batch.temperature_c[:n],
                           batch.rate_hz))
    dh = (chain.coarse_base_heading_deg() - heading_deg + 180.0) % 360.0 - 180.0
    assert abs(dh) < 1.0, dh


def test_honesty_check_can_fail():
    # the same runs with the filter told the sensors are 10x quieter than they are: its
    # sigma shrinks and the honesty bounds reject it
    quiet = {"gyro_arw_deg_rt_h": 5e-5, "accel_vrw_ug_rt_hz": 1.0,
             "gyro_drift_rw_deg_h_rt_s": 2.5e-5, "accel_bias_rw_ug_rt_s": 0.04}
    table = mc_table(sc, "realistic", range(1, 4), procedure={"self-calibration": quiet})
    assert np.max([v["rms_over_sigma"] for v in table.values()]) > 2.2


def test_hardware_config_without_sim_sections():
    # a chain on real hardware has no [sim] section: the filter falls back on its
    # navigation-grade defaults (procedures/_chain.py HARDWARE_DEFAULTS) and still aligns
    cfg = resolved_cfg("realistic", sim={"seed": 3})
    batch, _, c_rn = run_path(cfg, sc.build_path(cfg))
    bare = {k: v for k, v in cfg.items() if k in ("site", "imu")}
    chain = sc.make_chain(bare)
    chain.feed(batch)
    res = chain.result()
    err = euler_difference_arcsec(chain.c_rn(), c_rn[-1])
    sig = res["alignment"]["sigma"]
    assert abs(res["alignment"]["heading_deg"] - 1.0) * 3600 < 4 * sig["heading_arcsec"]
    for i, k in enumerate(("heading_arcsec", "pitch_arcsec", "roll_arcsec")):
        assert abs(err[i]) < 4 * sig[k], (k, err[i], sig[k])
    assert sig["heading_arcsec"] < 120.0
