"""The filter pass of the alignment chain: the error-state layout, the noise model and
one pass of the compiled loop (bench/nav/_chain_loop.py) over a block of samples.

The chain (procedures/_chain.py) sequences the passes: reverse and forward with the
first filter, then the fine alignment. Its first filter is the calibration filter (27
states: phi, dV, accel bias, gyro drift, gyro scale factor, 6 gyro misalignments, accel
scale factor, 3 accel misalignments) or, for the baseline, the 15-state alignment
filter with the uncalibrated errors as consider states. Both carry, from the noise
settings, the shaping states of the bias instability (Gauss-Markov parts of the accel
bias and gyro drift) and of the base sway (velocity, and displacement for the
oscillator model).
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
# the shaping states (bench/nav/_chain_loop.py): base (sway) velocity and displacement
# (n, u, e), the Gauss-Markov parts of the accel bias and gyro drift (x, y, z)
BASE_VEL, BASE_POS = slice(30, 33), slice(33, 36)
ACCEL_GM, GYRO_GM = slice(36, 39), slice(39, 42)
N_EXT = 42
_R_EARTH_M = 6.378e6
# scaled units: the report units (arcsec, mm/s, ~1 m, ug, deg/h, ppm, arcsec)
SCALE = np.concatenate([
    np.full(3, ARCSEC), np.full(3, 1e-3), [1.0 / _R_EARTH_M, 1.0, 1.0 / _R_EARTH_M],
    np.full(3, UG_MPS2), np.full(3, DEG_H), np.full(3, PPM), np.full(6, ARCSEC),
    np.full(3, PPM), np.full(3, ARCSEC), np.full(3, 1e-3), np.full(3, 1e-3),
    np.full(3, UG_MPS2), np.full(3, DEG_H)])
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

STATE_NAMES = (*NAMES, "base_vn", "base_vu", "base_ve", "base_xn", "base_xu", "base_xe",
               "Vx_gm", "Vy_gm", "Vz_gm", "eps_x_gm", "eps_y_gm", "eps_z_gm")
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

    def __init__(self, st: AlignmentFilter, rate_hz: float, calibrate: bool,
                 sway: np.ndarray | None = None) -> None:
        self.settings = st
        self.sway = sway
        self.calibrate = calibrate
        self.dt = 1.0 / rate_hz
        self.step_n = int(st.filter_step_samples)
        self.meas_every = max(1, int(round(rate_hz / st.measurement_rate_hz / self.step_n)))
        self.r_var = (st.zero_velocity_sigma_mps / 1e-3) ** 2
        self.gate = st.innovation_gate_sigma
        self._noise(st)
        base = np.r_[30:36] if self.period_s else np.r_[30:33] if self.tau_s else np.zeros(0)
        gm = np.r_[36:42] if self.bias_tau_s else np.zeros(0)
        self.consider_idx: np.ndarray | None = None
        if calibrate:
            self.first_idx = np.r_[CALIBRATION_IDX, gm, base].astype(np.int64)
        else:
            # the baseline carries what it does not calibrate as consider states, when
            # their 1-sigma is not zero
            assert isinstance(st, RotationAlignment)
            cons = CONSIDER_IDX if (st.uncalibrated_scale_factor_sigma_ppm > 0
                                    or st.uncalibrated_misalignment_sigma_arcsec > 0) \
                else np.zeros(0)
            self.consider_idx = cons.astype(np.int64)
            self.first_idx = np.r_[ALIGNMENT_IDX, cons, gm, base].astype(np.int64)
        # the calibration's residual scale factors and misalignments stay in the fine
        # alignment as consider states, with their covariance and their correlations
        # with the attitude
        self.fine_consider = FINE_CONSIDER_IDX if calibrate else np.zeros(0, np.int64)
        self.fine_idx = np.r_[ALIGNMENT_IDX, self.fine_consider, gm, base].astype(np.int64)

    def _noise(self, st: AlignmentFilter) -> None:
        """Process noise PSD ``q`` and shaping dynamics ``f_ext`` (42x42, scaled units).

        Drift and bias wander: a random walk on states 9-14, or, with ``bias_tau_s``,
        first-order Gauss-Markov parts m (36-41) of them: d(b)/dt = d(m)/dt = -m/tau + w,
        w of PSD 2 sigma^2 / tau (the random-walk keys). Base velocity v (30-32): none, a
        first-order Gauss-Markov process (tau), or with ``base_velocity_period_s`` a
        damped oscillator with displacement x (33-35): dx/dt = v,
        dv/dt = -w0^2 x - (2 / tau) v + w, w of PSD 4 sigma^2 / tau (stationary rms sigma).
        """
        q = np.zeros((N_EXT, N_EXT))
        f = np.zeros((N_EXT, N_EXT))
        for i in range(3):
            q[i, i] = (st.gyro_arw_deg_rt_h * 3600.0 / 60.0) ** 2           # arcsec^2/s
            q[3 + i, 3 + i] = (st.accel_vrw_ug_rt_hz * UG_MPS2 / 1e-3) ** 2  # (mm/s)^2/s
            q[6 + i, 6 + i] = 1e-12
        self.bias_tau_s = st.bias_tau_s
        self.gm_sigma = np.zeros(N_EXT)
        for whole, part, rw in ((9, 36, st.accel_bias_rw_ug_rt_s),
                                (12, 39, st.gyro_drift_rw_deg_h_rt_s)):
            for i in range(3):
                b, m = whole + i, part + i
                q[b, b] = rw ** 2
                if self.bias_tau_s:
                    q[m, m] = q[b, m] = q[m, b] = rw ** 2
                    f[b, m] = f[m, m] = -1.0 / self.bias_tau_s
                    self.gm_sigma[m] = rw * np.sqrt(self.bias_tau_s / 2.0)
        self.q, self.f_ext = q, f
        sigma = st.base_velocity_sigma_mps / 1e-3        # mm/s
        self.tau_s = st.base_velocity_tau_s if sigma > 0 else 0.0
        self.period_s = st.base_velocity_period_s if self.tau_s else 0.0
        w0 = 2.0 * np.pi / self.period_s if self.period_s else 0.0
        self._base_axes(np.full(3, sigma), np.full(3, w0), np.full(3, self.tau_s))

    def _base_axes(self, sigma: np.ndarray, w0: np.ndarray, tau: np.ndarray) -> None:
        """Base-velocity dynamics and noise per n axis: rms (mm/s), centre frequency
        (rad/s; 0: first order) and correlation time (s)."""
        q, f = self.q, self.f_ext
        self._loop_models: dict[tuple, object] = {}  # built from q and f: made again
        self.base_sigma, self.w0 = sigma, w0
        for i in range(3):
            v, x = 30 + i, 33 + i
            q[v, v] = f[v, v] = f[x, v] = f[v, x] = 0.0
            if self.period_s:
                f[x, v] = 1.0
                f[v, x] = -w0[i] ** 2
                f[v, v] = -2.0 / tau[i]
                q[v, v] = 4.0 * sigma[i] ** 2 / tau[i]   # (mm/s)^2/s
            elif self.tau_s:
                f[v, v] = -1.0 / tau[i]
                q[v, v] = 2.0 * sigma[i] ** 2 / tau[i]

    def set_base_attitude(self, c_bn: np.ndarray) -> None:
        """Split the surveyed sway (``sway``: lines of b-frame velocity) over the n axes
        of a base at attitude ``c_bn``: each axis's oscillator gets the rms of the lines
        it sees, their rms-weighted frequency, and the inverse of their frequency spread
        as correlation time (at most 20 / w0: a sway is never a pure line)."""
        if self.sway is None or not self.period_s:
            return
        var = (self.sway[:, :3] @ np.asarray(c_bn, float).T) ** 2 / 2.0 / 1e-6  # (mm/s)^2
        w = self.sway[:, 3]
        sigma, w0, tau = np.zeros(3), np.zeros(3), np.zeros(3)
        for i in range(3):
            tot = var[:, i].sum()
            wts = var[:, i] / tot if tot > 1e-12 else np.full(w.size, 1.0 / w.size)
            w0[i] = float(wts @ w)
            spread = float(np.sqrt(max(wts @ (w - w0[i]) ** 2, 0.0)))
            tau[i] = 1.0 / max(spread, 0.05 * w0[i])
            sigma[i] = np.sqrt(tot)
        self._base_axes(sigma, w0, tau)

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
        sig[BASE_POS] = self.base_sigma / np.where(self.w0 > 0, self.w0, np.inf)
        sig[ACCEL_GM] = self.gm_sigma[ACCEL_GM]
        sig[GYRO_GM] = self.gm_sigma[GYRO_GM]
        p = np.diag(np.maximum(sig, 1e-9) ** 2)
        # the whole bias is the constant (its prior) plus its Gauss-Markov part
        for whole, part in ((ACCEL_BIAS, ACCEL_GM), (GYRO_DRIFT, GYRO_GM)):
            for b, m in zip(range(whole.start, whole.stop), range(part.start, part.stop)):
                p[b, b] += sig[m] ** 2
                p[b, m] = p[m, b] = sig[m] ** 2
        return p[np.ix_(idx, idx)]

    def loop_model(self, idx: np.ndarray, consider: np.ndarray, gate: float) -> object:
        """The compiled loop's FilterModel for the states ``idx``."""
        from bench.nav import _chain_loop as cl  # compiled: numba loads on first use

        key = (idx.tobytes(), consider.tobytes(), float(gate))
        model = self._loop_models.get(key)
        if model is None:  # once per filter, not per block (_base_axes clears them)
            sub = np.ix_(idx, idx)
            f_ext = np.ascontiguousarray(self.f_ext[sub])
            model = cl.FilterModel(idx, SCALE, np.ascontiguousarray(self.q[sub]),
                                   self.step_n, self.meas_every, self.r_var, gate, consider,
                                   f_ext, cl.nonzeros(f_ext))
            self._loop_models[key] = model
        return model

    def run(self, f: FilterState, th: np.ndarray, dv: np.ndarray, name: str, phase: str,
            t_s: float) -> None:
        """One pass over the samples; FilterDiverged naming the procedure, phase, time."""
        from bench.nav import _chain_loop as cl  # compiled: numba loads on first use

        if th.shape[0] == 0:
            return
        arrays = cl.PassArrays(f.s, f.prev, f.est, f.comp, f.p, f.acc, f.counters, f.innov)
        model = self.loop_model(f.idx, f.consider, self.gate)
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
