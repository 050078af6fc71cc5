"""A path's predicted 1-sigma: the alignment chain's filter, covariance only (seconds).

``predict(path, cfg)`` builds the chain the procedure would run on that path
(``procedures._chain.AlignmentChain``: self-calibration when the path has a
``calibration`` phase, else the rotation-alignment baseline), with its states, noise
model, initial covariance, forward pass (the reverse pass moves the estimate, not the
covariance), hand-over and consider states, and
runs its compiled covariance propagation and updates over the path's ideal increments
(``bench.nav.covariance``). It returns the 1-sigma of every calibrated term at the end
of the calibration (what result.json's ``calibration.sigma`` reports) and of the
attitude at the end of the path (``alignment.sigma``), and the Table 7 bound: each
calibrated term's sigma over the agreement bound of method.md (8 ug, 3 ppm, 5").
"""

from __future__ import annotations

import math

import numpy as np

from bench.errors import ConfigError
from bench.nav.attitude import dcm_from_euler, dcm_to_quat
from bench.nav.covariance import covariance_loop, kinematics
from bench.path import Path
from bench.settings import of
from drivers.table.base import Axis
from procedures._chain import AlignmentChain
from procedures.chain_filter import GROUPS, N_EXT, POS, FilterState
from procedures.chain_settings import chain_settings

TABLE7_BOUNDS = {"accel_bias_ug": 8.0, "gyro_scale_factor_ppm": 3.0,
                 "gyro_misalignment_arcsec": 5.0}
CALIBRATION = "calibration"
# samples of the ideal increments held at a time (tens of MB), so a pass's memory is
# bounded whatever the path's length
CHUNK_SAMPLES = 1 << 16
# The most samples predict runs: the filter is the procedure's own, sample by sample
# (its propagation, I + F t + (F t)^2 / 2 over filter_step_samples, holds for short
# steps only; a coarser step or update cadence would be another filter), so its time
# grows with the duration, about 2.5 us a sample: 2e7 samples (1e5 s at 200 Hz) is about
# a minute. Every built-in path (at most 1440 s) is far below it.
MAX_SAMPLES = 20_000_000


def max_duration_s(rate_hz: float) -> float:
    """The longest path ``predict`` runs at the IMU rate ``rate_hz``."""
    return MAX_SAMPLES / rate_hz


def check_duration(path: Path, rate_hz: float) -> None:
    """ConfigError (exit 2) when the path is longer than ``max_duration_s``."""
    if path.duration_s * rate_hz > MAX_SAMPLES:
        raise ConfigError(
            f"path {path.name!r} lasts {path.duration_s:g} s: the covariance prediction "
            f"runs the procedure's filter sample by sample, at most {MAX_SAMPLES:.0e} "
            f"samples ({max_duration_s(rate_hz):g} s at imu.rate_hz {rate_hz:g}), about "
            "a minute; a coarser step would be another filter")


def _chain_for(path: Path, cfg: object) -> AlignmentChain:
    cal = [b for a, b, name in path.phases if name == CALIBRATION]
    if cal:
        from procedures.self_calibration import chain_cfg

        return AlignmentChain(chain_cfg(cfg, path), "self-calibration", calibrate=True,
                              switch_s=cal[0], path=path)
    coarse_s = chain_settings(cfg, "rotation-alignment").coarse_s
    return AlignmentChain(cfg, "rotation-alignment", calibrate=False, switch_s=coarse_s,
                          path=path)


def predict(path: Path, cfg: object, base_attitude_deg: tuple[float, float, float] | None = None
            ) -> dict:
    """Predicted 1-sigma of a path under cfg's noise model (see the module docstring)."""
    chain = _chain_for(path, cfg)
    if base_attitude_deg is None:
        att = of(cfg).sim.attitude
        base_attitude_deg = (att.heading_deg, att.pitch_deg, att.roll_deg)
    rate = chain.rate_hz
    m = chain.model
    m.set_base_attitude(dcm_from_euler(*np.radians(base_attitude_deg)))
    n = int(round(path.duration_s * rate))
    check_duration(path, rate)

    def samples(lo: int, hi: int):
        """C_r^n, dtheta, dv of samples [lo, hi), CHUNK_SAMPLES at a time (the memory
        of a pass is bounded whatever its length; the values are those of one array)."""
        for a in range(lo, hi, CHUNK_SAMPLES):
            t = (np.arange(a, min(hi, a + CHUNK_SAMPLES)) + 0.5) / rate
            inner, inner_rate = path.profile_deg(t, Axis.INNER)
            outer, outer_rate = path.profile_deg(t, Axis.OUTER)
            yield kinematics(inner, outer, inner_rate, outer_rate, rate, chain.lat_rad,
                             chain.height_m, base_attitude_deg)

    s = np.zeros(10)
    s[0] = 1.0
    s[7], s[8], s[9] = chain.lat_rad, chain.lon_rad, chain.height_m
    ns = min(chain.n_switch, n)
    idx = m.first_idx
    consider = np.isin(idx, m.consider_idx) if m.consider_idx is not None \
        else np.zeros(idx.size, np.bool_)
    p = m.initial_p(idx)

    def run(p, lo, hi, acc, counters, idx, consider):
        model = m.loop_model(idx, consider, 1e300)
        last = None
        for cc, tt, vv in samples(lo, hi):
            status = covariance_loop(p, s, acc, counters, cc, tt, vv, m.dt, False, model)
            if status != 0:
                raise ValueError(f"path {path.name!r}: the predicted covariance went "
                                 "non-positive-definite")
            last = cc[-1]
        return last

    # the reverse pass over [0, t_s] sets the forward pass's linearisation point only:
    # the forward pass starts again from the prior (procedures/_chain.py), so its
    # covariance does not depend on the reverse pass
    acc, counters = np.zeros((3, 19)), np.zeros(2, np.int64)
    c_end = run(p, 0, ns, acc, counters, idx, consider)
    sigma_cal = np.full(N_EXT, np.nan)
    sigma_cal[idx] = np.sqrt(np.maximum(np.diag(p), 0.0))
    if chain.calibrate:
        p_sup = np.zeros((N_EXT, N_EXT))
        p_sup[np.ix_(idx, idx)] = p
        p_sup[POS, POS] = np.eye(3)
        idx = m.fine_idx
        p = np.ascontiguousarray(p_sup[np.ix_(idx, idx)])
        consider = np.isin(idx, m.fine_consider)
    c_end = run(p, ns, n, acc, counters, idx, consider) if n > ns else c_end
    s[0:4] = dcm_to_quat(c_end)
    chain.filter = FilterState(idx, p, s, np.zeros(N_EXT), reverse=False)
    heading, pitch, roll = chain.euler_sigma_arcsec()
    out: dict = {"filter": chain.name, "duration_s": float(path.duration_s),
                 "attitude": {"heading_arcsec": float(heading), "pitch_arcsec": float(pitch),
                              "roll_arcsec": float(roll)}}
    if chain.calibrate:
        out["calibration"] = {g: dict(zip(names, sigma_cal[sl].tolist()))
                              for g, (sl, names) in GROUPS.items()
                              if g != "attitude_error_arcsec"}
        out["calibration_end_s"] = ns / rate
    out["bound"] = table7_bound(out.get("calibration"))
    return out


def table7_bound(calibration: dict | None) -> dict:
    """{"terms": {"accel_bias_ug.x": sigma, ...}, "normalised": {...}, "worst_normalised",
    "worst_term"}; empty terms and None when nothing is calibrated."""
    terms, norm = {}, {}
    for group, bound in TABLE7_BOUNDS.items():
        for axis, sig in ((calibration or {}).get(group) or {}).items():
            key = f"{group}.{axis}"
            terms[key] = float(sig)
            norm[key] = float(sig) / bound
    worst = max(norm, key=norm.__getitem__) if norm else None
    return {"terms": terms, "normalised": norm,
            "worst_normalised": norm[worst] if worst else None, "worst_term": worst,
            "bounds": dict(TABLE7_BOUNDS)}


def is_finite_bound(b: dict) -> bool:
    return b.get("worst_normalised") is not None and math.isfinite(b["worst_normalised"])
