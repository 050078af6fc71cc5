"""The alignment processing chain shared by self-calibration and rotation-alignment.

The flow of method.md ("The flow", steps 1-4), run on samples as they arrive:

1. ``coarse``: store the raw samples of [0, t_s] and solve the i0 coarse alignment
   (bench/nav/coarse.py) at t_s.
2. ``reverse``: navigate the stored samples from t_s back to 0 with the first filter
   running (gyro and Earth rate negated, velocity negated).
3. ``forward``: from 0 with the state the reverse pass reached (covariance mapped with
   T = diag(dV -1, drift -1)), first over the stored samples, then live, the first
   filter running until ``switch_s``.
4. ``fine-alignment``: the estimated errors stay compensated; the 15-state filter takes
   over (its covariance is the sub-block of the first one) until the end. After the
   calibration it carries the calibrated scale factors and misalignments as consider
   states (covariance and correlations kept, no gain): their residuals still tilt the
   attitude while the table turns. Without them the fine filter forgot that uncertainty
   and its pitch 1-sigma fell to half the error (Monte Carlo, seeds 1-20: pitch
   RMS/sigma 1.40 realistic, 1.90 disturbed; now 0.91 and 0.93, roll 1.03/1.30 ->
   0.85/0.89; the RMS errors equal within 2%, heading 5% lower:
   benchmarks/mc_self_calibration.py).

The self-calibration chain's first filter is the calibration filter (27 states: phi,
dV, accel bias, gyro drift, gyro scale factor, 6 gyro misalignments, accel scale factor,
3 accel misalignments); the baseline uses the 15-state alignment filter throughout.
Samples are processed in fixed blocks of one second of IMU time, so the result does
not depend on how the caller batched them.
"""

from __future__ import annotations

import math

import numpy as np

from bench.contracts import ChainHooks
from bench.errors import EXIT_FAULT, BenchError, ConfigError, FilterDiverged
from bench.nav.attitude import (
    ARCSEC,
    dcm_to_quat,
    euler_from_dcm,
    gimbal_dcm,
    quat_to_dcm,
    skew,
)
from bench.nav.coarse import coarse_align
from bench.nav.earth import UG_MPS2
from bench.nav.error_model import NAMES
from bench.nav.imu_errors import (
    ACCEL_MISALIGNMENT_KEYS,
    AXIS_KEYS,
    DEG_H,
    GYRO_MISALIGNMENT_KEYS,
    PPM,
    ImuErrors,
)
from bench.nav.kalman import check_covariance
from bench.path import Path
from drivers.imu.base import ImuBatch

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
# reverse-pass sign of each superset state (velocity, drift and base velocity flip)
REVERSE_SIGN = np.ones(N_EXT)
REVERSE_SIGN[DV] = -1.0
REVERSE_SIGN[GYRO_DRIFT] = -1.0
REVERSE_SIGN[BASE_VEL] = -1.0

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

AUTO = -1.0
# "auto" values with no [sim] section to derive them from: a navigation-grade FOG IMU on
# a lab bench (conventions.md "realistic")
HARDWARE_DEFAULTS = {"zero_velocity_sigma_mps": 0.002, "gyro_arw_deg_rt_h": 0.0005,
                     "accel_vrw_ug_rt_hz": 10.0, "gyro_drift_rw_deg_h_rt_s": 2.5e-4,
                     "accel_bias_rw_ug_rt_s": 0.4, "base_velocity_sigma_mps": 0.0,
                     "base_velocity_tau_s": 1.5}
# key -> (default, (lo, hi), help): the chain's part of [procedure.<name>]
CHAIN_SETTINGS: dict[str, tuple] = {
    # 305 s: t_s falls in a dwell of the calibration path (the outer turn before it ends
    # at ~300.2 s), so the coarse heading of the base (C_r^n with the gimbal angles at
    # t_s) does not depend on how late the runner started that turn
    "coarse_s": (305.0, (20.0, 600.0), "i0 coarse alignment time t_s, s"),
    "filter_step_samples": (4, (1, 50), "samples per covariance propagation step"),
    "measurement_rate_hz": (10.0, (0.5, 50.0), "zero-velocity update rate, Hz"),
    "zero_velocity_sigma_mps": (AUTO, (AUTO, 1.0), "zero-velocity measurement white-noise "
                                "1-sigma (vibration, and sway when base_velocity_sigma_mps "
                                "is 0), m/s; -1: auto"),
    "base_velocity_sigma_mps": (AUTO, (AUTO, 1.0), "1-sigma of the base sway velocity "
                                "(Gauss-Markov states beside dV; 0: none), m/s; -1: auto"),
    "base_velocity_tau_s": (AUTO, (AUTO, 1000.0), "correlation time of the base sway "
                            "velocity, s; -1: auto"),
    "innovation_gate_sigma": (1000.0, (5.0, 1e6),
                              "an innovation beyond this many sigma is a divergence"),
    "gyro_arw_deg_rt_h": (AUTO, (AUTO, 1.0), "filter gyro angle random walk, "
                          "deg/sqrt(h); -1: auto"),
    "accel_vrw_ug_rt_hz": (AUTO, (AUTO, 1e4), "filter accel white noise, ug/sqrt(Hz); -1: auto"),
    "gyro_drift_rw_deg_h_rt_s": (AUTO, (AUTO, 1.0), "filter drift random walk, "
                                 "deg/h/sqrt(s); -1: auto"),
    "accel_bias_rw_ug_rt_s": (AUTO, (AUTO, 1e3), "filter accel bias random walk, "
                              "ug/sqrt(s); -1: auto"),
    "initial_heading_sigma_deg": (1.0, (1e-3, 10.0), "coarse heading 1-sigma, deg"),
    "initial_tilt_sigma_arcsec": (120.0, (0.1, 3600.0), "coarse tilt 1-sigma, arcsec"),
    "initial_accel_bias_sigma_ug": (150.0, (0.1, 1e4), "prior accel bias 1-sigma, ug"),
    "initial_gyro_drift_sigma_deg_h": (0.05, (1e-5, 10.0), "prior gyro drift 1-sigma"),
    "initial_scale_factor_sigma_ppm": (300.0, (0.1, 1e4), "prior scale factor 1-sigma"),
    "initial_misalignment_sigma_arcsec": (60.0, (0.1, 3600.0), "prior misalignment 1-sigma"),
}
# the baseline's consider states: what it does not calibrate, as 1-sigma
BASELINE_SETTINGS: dict[str, tuple] = {
    "uncalibrated_scale_factor_sigma_ppm": (100.0, (0.0, 1e4), "1-sigma of the uncalibrated "
                                            "gyro and accel scale factors (consider states)"),
    "uncalibrated_misalignment_sigma_arcsec": (30.0, (0.0, 3600.0), "1-sigma of the "
                                               "uncalibrated misalignments (consider states)"),
}


def _sensor_defaults(cfg: dict) -> dict:
    """Filter noise defaults from what the bench knows of the sensor and the base.

    On simulated hardware the ``[sim.noise]`` and ``[sim.disturbance]`` sections play the
    part of the IMU data sheet and the site survey; the filter takes its noise model from
    them, with floors that keep it from becoming over-confident on noise-free data.
    """
    sim = cfg.get("sim") or {}
    noise, dist = sim.get("noise"), sim.get("disturbance")
    out: dict = {}
    if isinstance(noise, dict):
        tau = float(noise.get("bias_tau_s", 300.0)) or 300.0
        out["gyro_arw_deg_rt_h"] = max(float(noise.get("gyro_arw_deg_rt_h", 0.0)), 1e-5)
        out["accel_vrw_ug_rt_hz"] = max(float(noise.get("accel_white_ug_rt_hz", 0.0)), 0.5)
        bi_g = float(noise.get("gyro_bias_instability_deg_h", 0.0))
        bi_a = float(noise.get("accel_bias_instability_ug", 0.0))
        out["gyro_drift_rw_deg_h_rt_s"] = max(bi_g * math.sqrt(2.0 / tau), 1e-6)
        out["accel_bias_rw_ug_rt_s"] = max(bi_a * math.sqrt(2.0 / tau), 1e-3)
    if isinstance(dist, dict):
        amp = dist.get("sway_amplitude_deg") or {}
        per = dist.get("sway_period_s") or {}
        lever = float(np.linalg.norm(np.asarray(dist.get("lever_arm_m", [0, 0, 0]), float)))
        sway = period_weighted = 0.0
        for k in ("roll", "pitch", "yaw"):
            a, t = float(amp.get(k, 0.0)), float(per.get(k, 1.0)) or 1.0
            var = (math.radians(a) * 2.0 * math.pi / t * lever) ** 2 / 2.0
            sway += var
            period_weighted += var * t
        vib = float(dist.get("vibration_rms_mps", 0.0))
        # The sway velocity (periods of seconds) is strongly correlated: as white noise
        # it makes the filter read its slope as tilt (pitch RMS/sigma 2.1 over 10 seeds).
        # It gets first-order Gauss-Markov states of its rms. A Gauss-Markov process has
        # low-frequency power 2 sigma^2 tau that a sinusoid lacks; tau = P / (2 pi) (P the
        # rms-weighted sway period) makes the calibration over-cautious (RMS/sigma down to
        # 0.36), a third of it keeps every ratio in 0.5..2 (Monte Carlo, see
        # tests/test_self_calibration_mc.py). The vibration (2-20 Hz, decorrelated between
        # 10 Hz updates) stays in the white measurement noise.
        out["base_velocity_sigma_mps"] = math.sqrt(sway)
        out["base_velocity_tau_s"] = (period_weighted / sway / (6.0 * math.pi)
                                      if sway > 0 else 1.5)
        out["zero_velocity_sigma_mps"] = max(vib, 5e-4)
    return out


def chain_settings(cfg: dict, name: str, extra: dict | None = None) -> dict:
    """The chain's settings from cfg["procedure"][name] over the defaults (range-checked)."""
    given = (cfg.get("procedure") or {}).get(name) or {}
    auto = {**HARDWARE_DEFAULTS, **_sensor_defaults(cfg)}
    out = {}
    for key, (default, (lo, hi), _help) in {**CHAIN_SETTINGS, **(extra or {})}.items():
        value = given.get(key, default)
        if value is None or value == AUTO:
            value = auto.get(key, default)
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"procedure.{name}.{key}: expected a number, got {value!r}") \
                from None
        lo_ok = 0.0 if lo == AUTO else lo
        if not (lo_ok <= value <= hi):
            raise ConfigError(f"procedure.{name}.{key}={value:g} is outside "
                              f"[{lo_ok:g}, {hi:g}]" + (" (or -1 for auto)" if lo == AUTO else ""))
        out[key] = value
    return out


class IncompleteData(BenchError):
    """The IMU data ended before the chain could produce a result."""

    exit_code = EXIT_FAULT


class _Filter:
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


class AlignmentChain(ChainHooks):
    """Coarse -> reverse -> forward (first filter) -> fine alignment (15 states)."""

    def __init__(self, cfg: dict, name: str, *, calibrate: bool, switch_s: float,
                 path: Path) -> None:
        self.name = name
        self.calibrate = calibrate
        site = cfg.get("site") or {}
        self.lat_rad = math.radians(float(site.get("latitude_deg", 39.9)))
        self.lon_rad = math.radians(float(site.get("longitude_deg", 116.4)))
        self.height_m = float(site.get("height_m", 50.0))
        self.rate_hz = float((cfg.get("imu") or {}).get("rate_hz", 200.0))
        if not (50.0 <= self.rate_hz <= 2000.0):
            raise ConfigError(f"imu.rate_hz={self.rate_hz:g} is outside [50, 2000]")
        self.dt = 1.0 / self.rate_hz
        st = chain_settings(cfg, name, None if calibrate else BASELINE_SETTINGS)
        self.settings = st
        self.block_n = int(round(self.rate_hz))
        self.n_coarse = int(round(st["coarse_s"] * self.rate_hz))
        self.n_switch = int(round(switch_s * self.rate_hz))
        self.path = path
        self.end_s = path.duration_s
        if self.n_coarse > self.n_switch and calibrate:
            raise ConfigError(f"procedure.{name}.coarse_s={st['coarse_s']:g} is longer than the "
                              f"calibration part ({switch_s:g} s)")
        self.step_n = int(st["filter_step_samples"])
        self.meas_every = max(1, int(round(self.rate_hz / st["measurement_rate_hz"]
                                           / self.step_n)))
        self.r_var = (st["zero_velocity_sigma_mps"] / 1e-3) ** 2
        self.gate = st["innovation_gate_sigma"]
        q = np.zeros(N_EXT)
        q[PHI] = (st["gyro_arw_deg_rt_h"] * 3600.0 / 60.0) ** 2     # arcsec^2/s
        q[DV] = (st["accel_vrw_ug_rt_hz"] * UG_MPS2 / 1e-3) ** 2     # (mm/s)^2/s
        q[GYRO_DRIFT] = st["gyro_drift_rw_deg_h_rt_s"] ** 2
        q[ACCEL_BIAS] = st["accel_bias_rw_ug_rt_s"] ** 2
        q[POS] = 1e-12
        self.base_sigma = st["base_velocity_sigma_mps"] / 1e-3        # mm/s
        self.tau_s = st["base_velocity_tau_s"] if self.base_sigma > 0 else 0.0
        if self.tau_s:
            q[BASE_VEL] = 2.0 * self.base_sigma**2 / self.tau_s       # (mm/s)^2/s
        self.q_psd = q
        base = np.r_[30:33] if self.tau_s else np.zeros(0)
        self.consider_idx = None
        if calibrate:
            self.first_idx = np.r_[CALIBRATION_IDX, base].astype(np.int64)
        else:
            # the baseline carries what it does not calibrate as consider states, when
            # their 1-sigma is not zero
            cons = CONSIDER_IDX if (st["uncalibrated_scale_factor_sigma_ppm"] > 0
                                    or st["uncalibrated_misalignment_sigma_arcsec"] > 0) \
                else np.zeros(0)
            self.consider_idx = cons.astype(np.int64)
            self.first_idx = np.r_[ALIGNMENT_IDX, cons, base].astype(np.int64)
        # the calibration's residual scale factors and misalignments stay in the fine
        # alignment as consider states, with their covariance and their correlations
        # with the attitude (module docstring, step 4)
        self.fine_consider = FINE_CONSIDER_IDX if calibrate else np.zeros(0, np.int64)
        self.fine_idx = np.r_[ALIGNMENT_IDX, self.fine_consider, base].astype(np.int64)
        self.phase = "coarse"
        self.n_done = 0                 # samples consumed (sample slots)
        self.next_index = 0             # next expected sample index
        self._pending: list[tuple[np.ndarray, np.ndarray]] = []
        self._pending_n = 0
        self._last = (np.zeros(3), np.zeros(3))
        self._stored_th: list[np.ndarray] = []
        self._stored_dv: list[np.ndarray] = []
        self.coarse = None
        self.filter: _Filter | None = None
        self.frozen_sigma = np.full(N_EXT, np.nan)
        self.calibration_sigma = None
        self.calibration_est = None
        self._hist_t: list[float] = []
        self._hist_phase: list[str] = []
        self._hist_est: list[np.ndarray] = []
        self._hist_sig: list[np.ndarray] = []
        self._finished = False

    @staticmethod
    def settings_for(cfg: dict, name: str) -> dict:
        return chain_settings(cfg, name)

    # ---------------------------------------------------------------- input
    def feed(self, batch: ImuBatch) -> None:
        """Take new samples (gaps filled with the last sample) and process whole blocks."""
        if len(batch) == 0:
            return
        index = np.asarray(batch.index, dtype=np.int64)
        th = np.asarray(batch.dtheta_rad, dtype=float)
        dv = np.asarray(batch.dv_mps, dtype=float)
        keep = index >= self.next_index
        index, th, dv = index[keep], th[keep], dv[keep]
        if index.size == 0:
            return
        slots = index - self.next_index
        n = int(slots[-1]) + 1
        if n != index.size:  # lost samples: hold the previous increments
            fill_th = np.empty((n, 3))
            fill_dv = np.empty((n, 3))
            pos = np.searchsorted(slots, np.arange(n), side="right") - 1
            prev_th = np.vstack([self._last[0][None], th])
            prev_dv = np.vstack([self._last[1][None], dv])
            fill_th[:] = prev_th[pos + 1]
            fill_dv[:] = prev_dv[pos + 1]
            th, dv = fill_th, fill_dv
        self.next_index = int(index[-1]) + 1
        self._last = (th[-1].copy(), dv[-1].copy())
        self._pending.append((th, dv))
        self._pending_n += th.shape[0]
        if self._pending_n >= self.block_n:
            all_th = np.concatenate([p[0] for p in self._pending])
            all_dv = np.concatenate([p[1] for p in self._pending])
            m = (all_th.shape[0] // self.block_n) * self.block_n
            for k in range(0, m, self.block_n):
                self._block(all_th[k:k + self.block_n], all_dv[k:k + self.block_n])
            self._pending = [(all_th[m:], all_dv[m:])]
            self._pending_n = all_th.shape[0] - m

    def finish(self) -> None:
        """Process the samples left over (a partial block) at the end of the data."""
        if self._finished:
            return
        if self._pending_n:
            all_th = np.concatenate([p[0] for p in self._pending])
            all_dv = np.concatenate([p[1] for p in self._pending])
            self._block(all_th, all_dv)
            self._pending, self._pending_n = [], 0
        self._finished = True

    # ----------------------------------------------------------- processing
    def _block(self, th: np.ndarray, dv: np.ndarray) -> None:
        start = self.n_done
        end = start + th.shape[0]
        if self.phase == "coarse":
            cut = min(end, self.n_coarse) - start
            self._stored_th.append(th[:cut])
            self._stored_dv.append(dv[:cut])
            self.n_done = start + cut
            if self.n_done >= self.n_coarse:
                self._after_coarse()
            th, dv = th[cut:], dv[cut:]
            if th.shape[0] == 0:
                return
            start = self.n_done
        # forward processing, split at the switch to fine alignment
        if self.phase == "forward" and start < self.n_switch < start + th.shape[0]:
            cut = self.n_switch - start
            self._run(th[:cut], dv[:cut])
            self.n_done += cut
            self._switch()
            th, dv = th[cut:], dv[cut:]
        elif self.phase == "forward" and start == self.n_switch:
            self._switch()
        self._run(th, dv)
        self.n_done += th.shape[0]
        if self.phase == "forward" and self.n_done == self.n_switch:
            self._switch()
        self._check()
        self._record(self.n_done * self.dt)

    def _check(self) -> None:
        f = self.filter
        check_covariance(f.p, [STATE_NAMES[i] for i in f.idx], f"{self.name} {self.phase}",
                         self.n_done * self.dt)

    def _run(self, th: np.ndarray, dv: np.ndarray) -> None:
        from bench.nav import _chain_loop as cl  # compiled: numba loads on first use

        f = self.filter
        if th.shape[0] == 0:
            return
        status = cl.chain_loop(f.s, f.prev, f.est, f.comp, f.p, f.acc, f.counters,
                               np.ascontiguousarray(th), np.ascontiguousarray(dv), self.dt,
                               f.reverse, f.idx, SCALE, self.q_psd, self.step_n,
                               self.meas_every, self.r_var, self.gate, f.innov, f.consider,
                               self.tau_s)
        if status != cl.OK:
            what = ("its covariance went non-positive-definite" if status == cl.NOT_POSITIVE
                    else f"a zero-velocity innovation exceeded {self.gate:g} sigma "
                         f"(normalised innovations {np.round(f.innov, 1).tolist()})")
            raise FilterDiverged(f"{self.name}: the {self.phase} filter diverged near "
                                 f"IMU time {self.n_done * self.dt:.2f} s: {what}; check the "
                                 f"IMU data and procedure.{self.name} noise settings")

    def _initial_p(self, idx: np.ndarray) -> np.ndarray:
        st = self.settings
        sig = np.zeros(N_EXT)
        sig[PHI] = [st["initial_tilt_sigma_arcsec"], st["initial_heading_sigma_deg"] * 3600.0,
                    st["initial_tilt_sigma_arcsec"]]
        sig[DV] = 10.0
        sig[POS] = 1.0
        sig[ACCEL_BIAS] = st["initial_accel_bias_sigma_ug"]
        sig[GYRO_DRIFT] = st["initial_gyro_drift_sigma_deg_h"]
        sig[GYRO_SF] = st["initial_scale_factor_sigma_ppm"]
        sig[GYRO_MIS] = st["initial_misalignment_sigma_arcsec"]
        sig[ACCEL_SF] = st["initial_scale_factor_sigma_ppm"]
        sig[ACCEL_MIS] = st["initial_misalignment_sigma_arcsec"]
        if not self.calibrate:
            sig[GYRO_SF] = sig[ACCEL_SF] = st["uncalibrated_scale_factor_sigma_ppm"]
            sig[GYRO_MIS] = sig[ACCEL_MIS] = st["uncalibrated_misalignment_sigma_arcsec"]
        sig[BASE_VEL] = self.base_sigma
        return np.diag(np.maximum(sig[idx], 1e-9) ** 2)

    def _after_coarse(self) -> None:
        th = np.concatenate(self._stored_th)
        dv = np.concatenate(self._stored_dv)
        self.coarse = coarse_align(th, dv, self.rate_hz, self.lat_rad, self.height_m)
        s = np.zeros(10)
        s[0:4] = dcm_to_quat(self.coarse.c_rn)
        s[7], s[8], s[9] = self.lat_rad, self.lon_rad, self.height_m
        idx = self.first_idx
        self.phase = "reverse"
        self.filter = _Filter(idx, self._initial_p(idx), s, np.zeros(N_EXT), reverse=True,
                              consider=self.consider_idx)
        rth, rdv = th[::-1].copy(), dv[::-1].copy()
        n = th.shape[0]
        for k in range(0, n, self.block_n):
            self._run(rth[k:k + self.block_n], rdv[k:k + self.block_n])
            self._check()
            self._record((n - min(n, k + self.block_n)) * self.dt)
        # turn around: negate velocity, map the covariance, restart the step counters
        f = self.filter
        sign = REVERSE_SIGN[idx]
        p = f.p * np.outer(sign, sign)
        s = f.s.copy()
        s[4:7] = -s[4:7]
        est = f.est.copy()
        est[BASE_VEL] = -est[BASE_VEL]
        self.phase = "forward"
        self.filter = _Filter(idx, p, s, est, reverse=False, consider=self.consider_idx)
        for k in range(0, n, self.block_n):
            self._run(th[k:k + self.block_n], dv[k:k + self.block_n])
            self._record(min(n, k + self.block_n) * self.dt)
        self._stored_th, self._stored_dv = [], []

    def _switch(self) -> None:
        """End of the first filter: keep its estimate; the 15-state filter takes over."""
        f = self.filter
        if self.calibrate:
            self.calibration_sigma = f.sigma_super()
            self.calibration_est = f.est.copy()
            self.frozen_sigma = self.calibration_sigma.copy()
            idx = self.fine_idx
            p_sup = np.zeros((N_EXT, N_EXT))
            p_sup[np.ix_(f.idx, f.idx)] = f.p
            p_sup[POS, POS] = np.eye(3)
            p = p_sup[np.ix_(idx, idx)]
            new = _Filter(idx, p, f.s, f.est, reverse=False, consider=self.fine_consider)
            new.prev = f.prev
            new.acc = f.acc
            new.counters = f.counters
            self.filter = new
        self.phase = "fine-alignment"

    # --------------------------------------------------------------- output
    def _record(self, t_s: float) -> None:
        if self.filter is None:
            return
        sig = self.filter.sigma_super()
        sig = np.where(np.isnan(sig), self.frozen_sigma, sig)
        self._hist_t.append(t_s)
        self._hist_phase.append(self.phase)
        self._hist_est.append(self.filter.est.copy())
        self._hist_sig.append(sig)

    def c_rn(self) -> np.ndarray:
        return quat_to_dcm(self.filter.s[0:4])

    def errors(self, est: np.ndarray | None = None) -> ImuErrors:
        """The estimate as ImuErrors (report units)."""
        e = self.filter.est if est is None else est
        return ImuErrors(
            gyro_scale_factor_ppm=e[GYRO_SF] / PPM,
            gyro_misalignment_arcsec=e[GYRO_MIS] / ARCSEC,
            gyro_drift_deg_h=e[GYRO_DRIFT] / DEG_H,
            accel_bias_ug=e[ACCEL_BIAS] / UG_MPS2,
            accel_scale_factor_ppm=e[ACCEL_SF] / PPM,
            accel_misalignment_arcsec=e[ACCEL_MIS] / ARCSEC)

    def euler_sigma_arcsec(self) -> np.ndarray:
        """1-sigma of (heading, pitch, roll) from the phi covariance, arcsec."""
        f = self.filter
        c = self.c_rn()
        e0 = np.array(euler_from_dcm(c))
        jac = np.zeros((3, 3))
        h = 1e-6
        for i in range(3):
            d = np.zeros(3)
            d[i] = h
            e1 = np.array(euler_from_dcm((np.eye(3) + skew(d)) @ c))
            diff = (e1 - e0 + math.pi) % (2 * math.pi) - math.pi
            jac[:, i] = diff / h
        pos = [int(np.where(f.idx == i)[0][0]) for i in range(3)]
        p_phi = f.p[np.ix_(pos, pos)] * ARCSEC**2
        return np.sqrt(np.diag(jac @ p_phi @ jac.T)) / ARCSEC

    def live(self) -> dict:
        out = {"phase": self.phase, "time_s": (self.n_done + self._pending_n) * self.dt}
        if self.filter is not None:
            sig = self.filter.sigma_super()
            out["sigma"] = {g: dict(zip(names, np.round(sig[sl], 6).tolist()))
                            for g, (sl, names) in GROUPS.items() if not np.isnan(sig[sl][0])}
            est = self.filter.est / SCALE
            out["estimates"] = {g: dict(zip(names, est[sl].tolist()))
                                for g, (sl, names) in GROUPS.items()
                                if g in out["sigma"]}
            if "attitude_error_arcsec" in out["estimates"]:  # fed back: zero, +-3 sigma shown
                out["estimates"]["attitude_error_arcsec"] = dict.fromkeys(
                    out["estimates"]["attitude_error_arcsec"], 0.0)
        return out

    def history(self) -> dict:
        """Estimate and 1-sigma history, one row per second of IMU data processed."""
        est = np.array(self._hist_est).reshape(-1, N_EXT)
        sig = np.array(self._hist_sig).reshape(-1, N_EXT)
        out = {"t_s": np.array(self._hist_t), "phase": np.array(self._hist_phase),
               "groups": {}}
        for g, (sl, names) in GROUPS.items():
            values = est[:, sl] / SCALE[sl] if g != "attitude_error_arcsec" \
                else np.zeros_like(est[:, sl])
            out["groups"][g] = {"names": list(names), "values": values, "sigmas": sig[:, sl]}
        return out

    def alignment_result(self) -> dict:
        h, p, r = euler_from_dcm(self.c_rn())
        e = self.errors()
        sig = self.euler_sigma_arcsec()
        fs = self.filter.sigma_super()
        return {"heading_deg": math.degrees(h), "pitch_deg": math.degrees(p),
                "roll_deg": math.degrees(r),
                "gyro_drift_deg_h": dict(zip(AXIS_KEYS, e.gyro_drift_deg_h.tolist())),
                "accel_bias_ug": dict(zip(AXIS_KEYS, e.accel_bias_ug.tolist())),
                "sigma": {"heading_arcsec": float(sig[0]), "pitch_arcsec": float(sig[1]),
                          "roll_arcsec": float(sig[2]),
                          "gyro_drift_deg_h": dict(zip(AXIS_KEYS, fs[GYRO_DRIFT].tolist())),
                          "accel_bias_ug": dict(zip(AXIS_KEYS, fs[ACCEL_BIAS].tolist()))},
                "coarse_heading_deg": self.coarse_base_heading_deg()}

    def coarse_base_c_bn(self) -> np.ndarray:
        """C_b^n from the coarse alignment, with the path's gimbal angles at t_s."""
        inner, outer = self.path.angles_deg(np.array([self.coarse.t_s]))
        c_rb = gimbal_dcm(math.radians(inner[0]), math.radians(outer[0]))
        return self.coarse.c_rn @ c_rb.T

    def coarse_base_heading_deg(self) -> float:
        return math.degrees(euler_from_dcm(self.coarse_base_c_bn())[0])

    def calibration_result(self) -> dict:
        est = self.calibration_est if self.calibration_est is not None else self.filter.est
        sig = (self.calibration_sigma if self.calibration_sigma is not None
               else self.filter.sigma_super())
        d = self.errors(est).to_dict()
        sd = {}
        for g in ("accel_bias_ug", "gyro_scale_factor_ppm", "gyro_misalignment_arcsec",
                  "gyro_drift_deg_h", "accel_scale_factor_ppm", "accel_misalignment_arcsec"):
            sl, names = GROUPS[g]
            sd[g] = dict(zip(names, sig[sl].tolist()))
        d["sigma"] = sd
        return d

    def require_aligned(self) -> None:
        """Raise IncompleteData when the data ended before the coarse alignment did."""
        if self.filter is None or self.phase in ("coarse",):
            raise IncompleteData(f"{self.name}: only {self.n_done * self.dt:.1f} s of IMU data "
                                 f"processed, the coarse alignment needs "
                                 f"{self.n_coarse * self.dt:.1f} s; no result")
