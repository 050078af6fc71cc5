"""The alignment processing chain shared by self-calibration and rotation-alignment.

The flow of method.md ("The flow", steps 1-4), run on samples as they arrive:

1. ``coarse``: store the raw samples of [0, t_s] and solve the i0 coarse alignment
   (bench/nav/coarse.py) at t_s.
2. ``reverse``: navigate the stored samples from t_s back to 0 with the first filter
   running (gyro and Earth rate negated, velocity negated).
3. ``forward``: from 0 with the state and estimate the reverse pass reached, first over
   the stored samples, then live, the first filter running until ``switch_s``. Its
   covariance starts again from the prior: the stored samples are the ones the
   reverse pass has already used, and their information is counted once.
4. ``fine-alignment``: the estimated errors stay compensated; the 15-state filter takes
   over (its covariance is the sub-block of the first one) until the end. After the
   calibration it carries the calibrated scale factors and misalignments as consider
   states (covariance and correlations kept, no gain): their residuals still tilt the
   attitude while the table turns, and a fine filter without them would understate its
   tilt 1-sigma (the Monte Carlo figures: docs/notes/self-calibration-consider-states.md).

The filters (state layout, noise model, one pass of the compiled loop) are in
procedures/chain_filter.py, the settings with their "auto" values in
procedures/chain_settings.py; this module sequences the phases. Samples are processed
in fixed blocks of one second of IMU time, so the result does not depend on how the
caller batched them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bench.contracts import ChainHooks
from bench.errors import EXIT_FAULT, BenchError, ConfigError
from bench.nav.attitude import (
    ARCSEC,
    dcm_to_quat,
    euler_from_dcm,
    gimbal_dcm,
    quat_to_dcm,
    skew,
)
from bench.nav.coarse import CoarseResult, coarse_align
from bench.nav.earth import UG_MPS2
from bench.nav.imu_errors import AXIS_KEYS, DEG_H, PPM, ImuErrors
from bench.path import Path
from bench.result import instability_label
from bench.settings import of
from drivers.imu.base import ImuBatch
from procedures.chain_filter import (
    ACCEL_BIAS,
    ACCEL_MIS,
    ACCEL_SF,
    ALIGNMENT_IDX,
    BASE_VEL,
    CALIBRATION_IDX,
    GROUPS,
    GYRO_DRIFT,
    GYRO_MIS,
    GYRO_SF,
    N_EXT,
    POS,
    SCALE,
    FilterModel,
    FilterState,
    check,
)
from procedures.chain_settings import chain_settings, sway_lines

# the layout, re-exported for the tests and tools that read the chain's states
__all__ = ["ALIGNMENT_IDX", "CALIBRATION_IDX", "SCALE", "AlignmentChain", "IncompleteData"]


class IncompleteData(BenchError):
    """The IMU data ended before the chain could produce a result."""

    exit_code = EXIT_FAULT


class AlignmentChain(ChainHooks):
    """Coarse -> reverse -> forward (first filter) -> fine alignment (15 states)."""

    def __init__(self, cfg: object, name: str, *, calibrate: bool, switch_s: float,
                 path: Path) -> None:
        self.name = name
        self.calibrate = calibrate
        s = of(cfg)
        self.lat_rad = math.radians(s.site.latitude_deg)
        self.lon_rad = math.radians(s.site.longitude_deg)
        self.height_m = s.site.height_m
        self.rate_hz = float(s.imu.rate_hz)
        self.dt = 1.0 / self.rate_hz
        st = chain_settings(s, name)
        self.settings = st
        self.block_n = int(round(self.rate_hz))
        self.n_coarse = int(round(st.coarse_s * self.rate_hz))
        self.n_switch = int(round(switch_s * self.rate_hz))
        self.path = path
        self.end_s = path.duration_s
        if self.n_coarse > self.n_switch and calibrate:  # the path's, not a setting's, end
            raise ConfigError(f"procedure.{name}.coarse_s={st.coarse_s:g} is longer than the "
                              f"calibration part of the path ({switch_s:g} s)")
        self.model = FilterModel(st, self.rate_hz, calibrate, sway_lines(s, name))
        # the fine filter follows the drift and the bias instability too: its estimates
        # are of their value at the end of the data
        self.bias_instants_s: tuple[float, ...] = (self.end_s,)
        self.phase = "coarse"
        self.n_done = 0                 # samples consumed (sample slots)
        self.next_index = 0             # next expected sample index
        self._pending: list[tuple[np.ndarray, np.ndarray]] = []
        self._pending_n = 0
        self._last = (np.zeros(3), np.zeros(3))
        self._stored_th: list[np.ndarray] = []
        self._stored_dv: list[np.ndarray] = []
        self.coarse: CoarseResult | None = None
        self.filter: FilterState | None = None
        self.frozen_sigma = np.full(N_EXT, np.nan)
        self.calibration_sigma: np.ndarray | None = None
        self.calibration_est: np.ndarray | None = None
        self._hist_t: list[float] = []
        self._hist_phase: list[str] = []
        self._hist_est: list[np.ndarray] = []
        self._hist_sig: list[np.ndarray] = []
        self._finished = False

    @property
    def _f(self) -> FilterState:
        """The running filter (there is one from the end of the coarse alignment on)."""
        assert self.filter is not None, "no filter before the coarse alignment"
        return self.filter

    @property
    def _coarse(self) -> CoarseResult:
        assert self.coarse is not None, "no coarse alignment yet"
        return self.coarse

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
        check(self._f, f"{self.name} {self.phase}", self.n_done * self.dt)

    def _run(self, th: np.ndarray, dv: np.ndarray) -> None:
        self.model.run(self._f, th, dv, self.name, self.phase, self.n_done * self.dt)

    def _after_coarse(self) -> None:
        th = np.concatenate(self._stored_th)
        dv = np.concatenate(self._stored_dv)
        coarse = coarse_align(th, dv, self.rate_hz, self.lat_rad, self.height_m)
        self.coarse = coarse
        s = np.zeros(10)
        s[0:4] = dcm_to_quat(coarse.c_rn)
        s[7], s[8], s[9] = self.lat_rad, self.lon_rad, self.height_m
        idx = self.model.first_idx
        self.model.set_base_attitude(self.coarse_base_c_bn())
        self.phase = "reverse"
        self.filter = FilterState(idx, self.model.initial_p(idx), s, np.zeros(N_EXT), reverse=True,
                              consider=self.model.consider_idx)
        rth, rdv = th[::-1].copy(), dv[::-1].copy()
        n = th.shape[0]
        for k in range(0, n, self.block_n):
            self._run(rth[k:k + self.block_n], rdv[k:k + self.block_n])
            self._check()
            self._record((n - min(n, k + self.block_n)) * self.dt)
        # turn around: negate velocity, restart the step counters. The forward pass
        # keeps the reverse pass's estimate (its linearisation point) but not its
        # covariance: it reads the same samples again, and a covariance carried over
        # would count their information twice (1-sigma too small by up to sqrt 2).
        # It starts from the prior, so its 1-sigma is what one pass supports.
        f = self._f
        p = self.model.initial_p(idx)
        s = f.s.copy()
        s[4:7] = -s[4:7]
        est = f.est.copy()
        est[BASE_VEL] = -est[BASE_VEL]
        self.phase = "forward"
        self.filter = FilterState(idx, p, s, est, reverse=False, consider=self.model.consider_idx)
        for k in range(0, n, self.block_n):
            self._run(th[k:k + self.block_n], dv[k:k + self.block_n])
            self._record(min(n, k + self.block_n) * self.dt)
        self._stored_th, self._stored_dv = [], []

    def _switch(self) -> None:
        """End of the first filter: keep its estimate; the 15-state filter takes over."""
        f = self._f
        if self.calibrate:
            self.calibration_sigma = f.sigma_super()
            self.calibration_est = f.est.copy()
            self.frozen_sigma = self.calibration_sigma.copy()
            idx = self.model.fine_idx
            p_sup = np.zeros((N_EXT, N_EXT))
            p_sup[np.ix_(f.idx, f.idx)] = f.p
            p_sup[POS, POS] = np.eye(3)
            p = p_sup[np.ix_(idx, idx)]
            new = FilterState(idx, p, f.s, f.est, reverse=False,
                              consider=self.model.fine_consider)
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
        return quat_to_dcm(self._f.s[0:4])

    def errors(self, est: np.ndarray | None = None) -> ImuErrors:
        """The estimate as ImuErrors (report units)."""
        e = self._f.est if est is None else est
        return ImuErrors(
            gyro_scale_factor_ppm=e[GYRO_SF] / PPM,
            gyro_misalignment_arcsec=e[GYRO_MIS] / ARCSEC,
            gyro_drift_deg_h=e[GYRO_DRIFT] / DEG_H,
            accel_bias_ug=e[ACCEL_BIAS] / UG_MPS2,
            accel_scale_factor_ppm=e[ACCEL_SF] / PPM,
            accel_misalignment_arcsec=e[ACCEL_MIS] / ARCSEC)

    def euler_sigma_arcsec(self) -> np.ndarray:
        """1-sigma of (heading, pitch, roll) from the phi covariance, arcsec."""
        f = self._f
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
        out: dict[str, Any] = {"phase": self.phase,
                               "time_s": (self.n_done + self._pending_n) * self.dt}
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
        groups: dict[str, dict] = {}
        for g, (sl, names) in GROUPS.items():
            values = est[:, sl] / SCALE[sl] if g != "attitude_error_arcsec" \
                else np.zeros_like(est[:, sl])
            groups[g] = {"names": list(names), "values": values, "sigmas": sig[:, sl]}
        return {"t_s": np.array(self._hist_t), "phase": np.array(self._hist_phase),
                "groups": groups}

    def alignment_result(self) -> dict:
        h, p, r = euler_from_dcm(self.c_rn())
        e = self.errors()
        sig = self.euler_sigma_arcsec()
        fs = self._f.sigma_super()
        now = instability_label(self.n_done * self.dt)
        return {"heading_deg": math.degrees(h), "pitch_deg": math.degrees(p),
                "roll_deg": math.degrees(r),
                "gyro_drift_deg_h": dict(zip(AXIS_KEYS, e.gyro_drift_deg_h.tolist())),
                "accel_bias_ug": dict(zip(AXIS_KEYS, e.accel_bias_ug.tolist())),
                "sigma": {"heading_arcsec": float(sig[0]), "pitch_arcsec": float(sig[1]),
                          "roll_arcsec": float(sig[2]),
                          "gyro_drift_deg_h": dict(zip(AXIS_KEYS, fs[GYRO_DRIFT].tolist())),
                          "accel_bias_ug": dict(zip(AXIS_KEYS, fs[ACCEL_BIAS].tolist()))},
                "coarse_heading_deg": self.coarse_base_heading_deg(),
                "refers_to": {"gyro_drift_deg_h": now, "accel_bias_ug": now}}

    def coarse_base_c_bn(self) -> np.ndarray:
        """C_b^n from the coarse alignment, with the path's gimbal angles at t_s."""
        inner, outer = self.path.angles_deg(np.array([self._coarse.t_s]))
        c_rb = gimbal_dcm(math.radians(inner[0]), math.radians(outer[0]))
        return self._coarse.c_rn @ c_rb.T

    def coarse_base_heading_deg(self) -> float:
        return math.degrees(euler_from_dcm(self.coarse_base_c_bn())[0])

    def calibration_result(self) -> dict:
        est = self.calibration_est if self.calibration_est is not None else self._f.est
        sig = (self.calibration_sigma if self.calibration_sigma is not None
               else self._f.sigma_super())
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
