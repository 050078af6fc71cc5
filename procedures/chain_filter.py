"""The filter pass of the alignment chain: the error-state layout, the noise model and
one pass of the compiled loop (bench/nav/_chain_loop.py) over a block of samples.

The chain (procedures/_chain.py) sequences the passes: reverse and forward with the
first filter, then the fine alignment. Its first filter is the calibration filter (27
states: phi, dV, accel bias, gyro drift, gyro scale factor, 6 gyro misalignments, accel
scale factor, 3 accel misalignments) or, for the baseline, the 15-state alignment
filter with the uncalibrated errors as consider states.
"""

from __future__ import annotations

import numpy as np

from bench.errors import FilterDiverged
from bench.nav.attitude import ARCSEC
from bench.nav.earth import UG_MPS2
from bench.nav.error_model import NAMES
from bench.nav.imu_errors import (
    ACCEL_MISALIGNMENT_KEYS,
    AXIS_KEYS,
    DEG_H,
    GYRO_MISALIGNMENT_KEYS,
    PPM,
)
from bench.nav.kalman import check_covariance
from bench.settings.procedures import AlignmentFilter, RotationAlignment

# superset layout (bench/nav/error_model.py)
PHI, DV, POS = slice(0, 3), slice(3, 6), slice(6, 9)
ACCEL_BIAS, GYRO_DRIFT, GYRO_SF = slice(9, 12), slice(12, 15), slice(15, 18)
GYRO_MIS, ACCEL_SF, ACCEL_MIS = slice(18, 24), slice(24, 27), slice(27, 30)
BASE_VEL = slice(30, 33)  # base (sway) velocity shaping states (bench/nav/_chain_loop.py)
N_EXT = 33
_R_EARTH_M = 6.378e6
# scaled units: the report units (arcsec, mm/s, ~1 m, ug, deg/h, ppm, arcsec)
SCALE = np.concatenate([
    np.full(3, ARCSEC), np.full(3, 1e-3), [1.0 / _R_EARTH_M, 1.0, 1.0 / _R_EARTH_M],
    np.full(3, UG_MPS2), np.full(3, DEG_H), np.full(3, PPM), np.full(6, ARCSEC),
    np.full(3, PPM), np.full(3, ARCSEC), np.full(3, 1e-3)])
CALIBRATION_IDX = np.r_[0:6, 9:30].astype(np.int64)   # 27 states
ALIGNMENT_IDX = np.r_[0:15].astype(np.int64)          # 15 states
# the baseline's consider states: gyro scale factors, the gyro misalignments xz, yx, yz, zx
# and the accelerometer scale factors and misalignments. Not xy and zy: carried as
# consider states they make heading unobservable in the linear model (its 1-sigma
# grows to ~3000"), see procedures/rotation_alignment.py
CONSIDER_IDX = np.r_[15:18, 19:23, 24:30].astype(np.int64)
# the fine alignment's consider states after a calibration: gyro scale factors and
# misalignments, accel scale factors and misalignments (fed back, their residual kept)
FINE_CONSIDER_IDX = np.r_[15:30].astype(np.int64)

STATE_NAMES = (*NAMES, "base_vn", "base_vu", "base_ve")
GROUPS: dict[str, tuple[slice, tuple[str, ...]]] = {
    "attitude_error_arcsec": (PHI, ("n", "u", "e")),
    "accel_bias_ug": (ACCEL_BIAS, AXIS_KEYS),
    "gyro_drift_deg_h": (GYRO_DRIFT, AXIS_KEYS),
    "gyro_scale_factor_ppm": (GYRO_SF, AXIS_KEYS),
    "gyro_misalignment_arcsec": (GYRO_MIS, GYRO_MISALIGNMENT_KEYS),
    "accel_scale_factor_ppm": (ACCEL_SF, AXIS_KEYS),
    "accel_misalignment_arcsec": (ACCEL_MIS, ACCEL_MISALIGNMENT_KEYS),
}


class FilterState:
    """State of one pass of the compiled loop (nav state, estimate, covariance)."""

    def __init__(self, idx: np.ndarray, p: np.ndarray, s: np.ndarray, est: np.ndarray,
                 reverse: bool, consider: np.ndarray | None = None) -> None:
        self.idx = idx
        self.p = np.ascontiguousarray(p)
        self.s = s
        self.est = est
        self.comp = np.zeros(18)
        self.consider = np.isin(idx, consider) if consider is not None \
            else np.zeros(idx.size, np.bool_)
        from bench.nav import _chain_loop as cl  # compiled: numba loads on first use

        cl.update_compensation(self.est, self.comp)
        self.prev = np.zeros(6)
        self.acc = np.zeros((3, 19))
        self.counters = np.zeros(2, np.int64)
        self.innov = np.zeros(3)
        self.reverse = reverse

    def sigma_super(self) -> np.ndarray:
        out = np.full(N_EXT, np.nan)
        out[self.idx] = np.sqrt(np.maximum(np.diag(self.p), 0.0))
        return out


class FilterModel:
    """The noise model and timing of the chain's filters, from its settings."""

    def __init__(self, st: AlignmentFilter, rate_hz: float, calibrate: bool) -> None:
        self.settings = st
        self.calibrate = calibrate
        self.dt = 1.0 / rate_hz
        self.step_n = int(st.filter_step_samples)
        self.meas_every = max(1, int(round(rate_hz / st.measurement_rate_hz / self.step_n)))
        self.r_var = (st.zero_velocity_sigma_mps / 1e-3) ** 2
        self.gate = st.innovation_gate_sigma
        q = np.zeros(N_EXT)
        q[PHI] = (st.gyro_arw_deg_rt_h * 3600.0 / 60.0) ** 2     # arcsec^2/s
        q[DV] = (st.accel_vrw_ug_rt_hz * UG_MPS2 / 1e-3) ** 2     # (mm/s)^2/s
        q[GYRO_DRIFT] = st.gyro_drift_rw_deg_h_rt_s ** 2
        q[ACCEL_BIAS] = st.accel_bias_rw_ug_rt_s ** 2
        q[POS] = 1e-12
        self.base_sigma = st.base_velocity_sigma_mps / 1e-3        # mm/s
        self.tau_s = st.base_velocity_tau_s if self.base_sigma > 0 else 0.0
        if self.tau_s:
            q[BASE_VEL] = 2.0 * self.base_sigma**2 / self.tau_s    # (mm/s)^2/s
        self.q_psd = q
        base = np.r_[30:33] if self.tau_s else np.zeros(0)
        self.consider_idx: np.ndarray | None = None
        if calibrate:
            self.first_idx = np.r_[CALIBRATION_IDX, base].astype(np.int64)
        else:
            # the baseline carries what it does not calibrate as consider states, when
            # their 1-sigma is not zero
            assert isinstance(st, RotationAlignment)
            cons = CONSIDER_IDX if (st.uncalibrated_scale_factor_sigma_ppm > 0
                                    or st.uncalibrated_misalignment_sigma_arcsec > 0) \
                else np.zeros(0)
            self.consider_idx = cons.astype(np.int64)
            self.first_idx = np.r_[ALIGNMENT_IDX, cons, base].astype(np.int64)
        # the calibration's residual scale factors and misalignments stay in the fine
        # alignment as consider states, with their covariance and their correlations
        # with the attitude
        self.fine_consider = FINE_CONSIDER_IDX if calibrate else np.zeros(0, np.int64)
        self.fine_idx = np.r_[ALIGNMENT_IDX, self.fine_consider, base].astype(np.int64)

    def initial_p(self, idx: np.ndarray) -> np.ndarray:
        """The prior covariance of the states ``idx`` (scaled units)."""
        st = self.settings
        sig = np.zeros(N_EXT)
        sig[PHI] = [st.initial_tilt_sigma_arcsec, st.initial_heading_sigma_deg * 3600.0,
                    st.initial_tilt_sigma_arcsec]
        sig[DV] = 10.0
        sig[POS] = 1.0
        sig[ACCEL_BIAS] = st.initial_accel_bias_sigma_ug
        sig[GYRO_DRIFT] = st.initial_gyro_drift_sigma_deg_h
        sig[GYRO_SF] = st.initial_scale_factor_sigma_ppm
        sig[GYRO_MIS] = st.initial_misalignment_sigma_arcsec
        sig[ACCEL_SF] = st.initial_scale_factor_sigma_ppm
        sig[ACCEL_MIS] = st.initial_misalignment_sigma_arcsec
        if isinstance(st, RotationAlignment) and not self.calibrate:
            sig[GYRO_SF] = sig[ACCEL_SF] = st.uncalibrated_scale_factor_sigma_ppm
            sig[GYRO_MIS] = sig[ACCEL_MIS] = st.uncalibrated_misalignment_sigma_arcsec
        sig[BASE_VEL] = self.base_sigma
        return np.diag(np.maximum(sig[idx], 1e-9) ** 2)

    def run(self, f: FilterState, th: np.ndarray, dv: np.ndarray, name: str, phase: str,
            t_s: float) -> None:
        """One pass over the samples; FilterDiverged naming the procedure, phase, time."""
        from bench.nav import _chain_loop as cl  # compiled: numba loads on first use

        if th.shape[0] == 0:
            return
        arrays = cl.PassArrays(f.s, f.prev, f.est, f.comp, f.p, f.acc, f.counters, f.innov)
        model = cl.FilterModel(f.idx, SCALE, self.q_psd, self.step_n, self.meas_every,
                               self.r_var, self.gate, f.consider, self.tau_s)
        status = cl.chain_loop(arrays, np.ascontiguousarray(th), np.ascontiguousarray(dv),
                               self.dt, f.reverse, model)
        if status != cl.OK:
            what = ("its covariance went non-positive-definite" if status == cl.NOT_POSITIVE
                    else f"a zero-velocity innovation exceeded {self.gate:g} sigma "
                         f"(normalised innovations {np.round(f.innov, 1).tolist()})")
            raise FilterDiverged(f"{name}: the {phase} filter diverged near IMU time "
                                 f"{t_s:.2f} s: {what}; check the IMU data and "
                                 f"procedure.{name} noise settings")


def check(f: FilterState, where: str, t_s: float) -> None:
    """The covariance stays positive definite (bench.nav.kalman.check_covariance)."""
    check_covariance(f.p, [STATE_NAMES[i] for i in f.idx], where, t_s)
