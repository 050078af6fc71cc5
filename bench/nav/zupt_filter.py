"""Zero-velocity error-state Kalman filter for a multi-position calibration on a base at rest.

The sensor errors are what the sensor does (conventions.md): random constants (the 21
sensor states of bench/nav/error_model.py), plus, when the data sheet gives a bias
instability, a first-order Gauss-Markov process on top of the accelerometer bias and of
the gyro drift (sigma and correlation time tau):

    grad(t) = grad_c + b_a(t),   eps(t) = eps_c + b_g(t),   db/dt = -b / tau + w,
    E[w w] = 2 sigma^2 / tau  (stationary: E[b b] = sigma^2)

States: the 30 of bench/nav/error_model.py, then b_a (x, y, z) and b_g (x, y, z) when
their sigma is positive. The constants' estimates and 1-sigma are the calibration: what
a lab compensates; the Gauss-Markov part is reported beside them as the instability at
the end of the data. Modelling the instability as a random walk on the constant instead
makes the filter estimate the bias *now* and print a 1-sigma that covers that, not the
constant.

Loop: the strapdown (bench/nav/strapdown.py, vertical channel free) navigates the raw
increments; every ``step_samples`` samples the covariance is propagated (second-order
transition of the averaged error model) and, at the steps flagged in ``update_steps``,
the velocity is compared with zero (Joseph form). The navigation states are fed back
(closed loop); the sensor states accumulate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bench.nav import error_model as em
from bench.nav.attitude import ARCSEC, DEG, dcm_to_quat
from bench.nav.coarse import coarse_align
from bench.nav.earth import UG_MPS2
from bench.nav.errors import FilterDiverged
from bench.nav.imu_errors import DEG_H, ImuErrors

N_TRUTH = 36  # the truth model of the analysis (bench/nav/_zupt_loop.py)
ACC_GM = "accel_bias_instability"
GYRO_GM = "gyro_drift_instability"


@dataclass
class ZuptNoise:
    """The filter's sensor and measurement noise model (data-sheet units)."""

    arw_deg_rt_h: float = 0.0005
    vrw_ug_rt_hz: float = 10.0
    zupt_sigma_mps: float = 0.002
    gyro_instability_deg_h: float = 0.003
    accel_instability_ug: float = 5.0
    tau_s: float = 300.0


# prior 1-sigma of the 30 states (SI): coarse attitude, rest, the site, the sensor errors
PRIOR_SIGMA = np.concatenate([[30 * ARCSEC, 0.5 * DEG, 30 * ARCSEC], [0.01] * 3,
                              [1.0 / 6.4e6, 1.0, 1.0 / 6.4e6], [200 * UG_MPS2] * 3,
                              [0.05 * DEG_H] * 3, [300e-6] * 3, [100 * ARCSEC] * 6,
                              [300e-6] * 3, [100 * ARCSEC] * 3])


MODELS = ("gauss-markov", "random-walk")


class ZuptFilter:
    """Closed-loop error Kalman filter over the strapdown, zero-velocity updates at the
    flagged steps, sensor errors = constants + Gauss-Markov instability.

    ``model="random-walk"`` instead drives the constant bias and drift states with the
    instability's low-frequency power (2 sigma^2 / tau) and carries no Gauss-Markov
    states: the estimate then follows the bias at the end of the data, not the constant.
    ``truth`` (a noise model) runs the truth-model covariance analysis beside the filter
    (bench/nav/_zupt_loop.py): ``true_sigma()`` is then the 1-sigma of the estimates'
    actual errors under that model.
    """

    def __init__(self, lat_rad: float, lon_rad: float, height_m: float, rate_hz: float,
                 update_steps: np.ndarray, noise: ZuptNoise, coarse_samples: int,
                 step_samples: int = 20, t0_s: float = 0.0, model: str = "gauss-markov",
                 truth: ZuptNoise | None = None) -> None:
        if model not in MODELS:
            raise ValueError(f"model={model!r}: expected one of {MODELS}")
        self.lat, self.lon, self.h = float(lat_rad), float(lon_rad), float(height_m)
        self.rate_hz = float(rate_hz)
        self.step_n = int(step_samples)
        self.t0_s = float(t0_s)
        self.coarse_n = int(coarse_samples)
        self.flags = np.ascontiguousarray(update_steps, dtype=np.bool_)
        self.noise, self.model = noise, model
        self.tau = float(noise.tau_s)
        sig_a = noise.accel_instability_ug * UG_MPS2
        sig_g = noise.gyro_instability_deg_h * DEG_H
        q = np.zeros(em.N_STATES)
        q[em.PHI] = (noise.arw_deg_rt_h * DEG / 60.0) ** 2
        q[em.DV] = (noise.vrw_ug_rt_hz * UG_MPS2) ** 2
        gm_of, sig0 = [-1] * em.N_STATES, list(PRIOR_SIGMA)
        self.gm: dict[str, np.ndarray] = {}
        for name, of, sig in ((ACC_GM, em.ACC_BIAS, sig_a), (GYRO_GM, em.GYRO_DRIFT, sig_g)):
            if sig <= 0:
                continue
            if model == "random-walk":
                q[of] = 2.0 * sig ** 2 / self.tau
                continue
            self.gm[name] = len(gm_of) + np.arange(3)
            gm_of += list(of)
            sig0 += [sig] * 3
            q = np.concatenate([q, np.full(3, 2.0 * sig ** 2 / self.tau)])
        self.n = len(gm_of)
        self.gm_of = np.array(gm_of, dtype=np.int64)
        self.q = q
        self.P = np.diag(np.array(sig0) ** 2)
        self.x = np.zeros(self.n)
        self.r_var = noise.zupt_sigma_mps ** 2
        self.truth = truth
        self._init_truth()
        rows = self.flags.size
        self.hist_x = np.full((rows, 21), np.nan)
        self.hist_s = np.full((rows, 21), np.nan)
        self.s = np.zeros(10)
        self.prev = np.zeros(6)
        self.acc = np.zeros((3, 19))
        self.counters = np.zeros(2, dtype=np.int64)
        self.state_ready = False
        self._pending: list[tuple[np.ndarray, np.ndarray]] = []
        self._n_pending = 0
        self.k = 0          # samples processed by the filter

    def _init_truth(self) -> None:
        m = N_TRUTH
        self.c = np.zeros((1, 1))
        self.q_true = np.zeros(m)
        self.tau_true = 1.0
        self.r_true = self.r_var
        if self.truth is None:
            return
        t = self.truth
        sig = np.concatenate([PRIOR_SIGMA, np.full(3, t.accel_instability_ug * UG_MPS2),
                              np.full(3, t.gyro_instability_deg_h * DEG_H)])
        self.tau_true = float(t.tau_s)
        self.r_true = t.zupt_sigma_mps ** 2
        self.q_true[em.PHI] = (t.arw_deg_rt_h * DEG / 60.0) ** 2
        self.q_true[em.DV] = (t.vrw_ug_rt_hz * UG_MPS2) ** 2
        self.q_true[30:] = 2.0 * sig[30:] ** 2 / self.tau_true
        self.c = np.zeros((m + self.n, m + self.n))
        self.c[:m, :m] = np.diag(sig ** 2)

    @property
    def time_s(self) -> float:
        """Time of the filter's estimate (end of the last step processed)."""
        return self.t0_s + self.k / self.rate_hz

    def feed(self, g: np.ndarray, a: np.ndarray) -> None:
        """Increments of consecutive samples (the first ``coarse_samples`` at rest)."""
        if not self.state_ready:
            self._pending.append((g, a))
            self._n_pending += g.shape[0]
            if self._n_pending < self.coarse_n:
                return
            g = np.concatenate([p[0] for p in self._pending])
            a = np.concatenate([p[1] for p in self._pending])
            self._pending = []
            # i0 coarse alignment: on a swaying base a static gyrocompass reads the sway
            # rate as Earth rate; the i0 method integrates it away. Its C_r0^i0 is C_r^n
            # at the window's start, where the navigation starts.
            c_rn = coarse_align(g[:self.coarse_n], a[:self.coarse_n], self.rate_hz,
                                self.lat, self.h).c_r0_i0
            self.s[0:4] = dcm_to_quat(c_rn)
            self.s[7:10] = self.lat, self.lon, self.h
            self.state_ready = True
        from bench.nav import _zupt_loop as _zl  # compiled: numba loads on first use

        status = _zl.zupt_loop(
            self.s, self.prev, self.acc, self.counters, self.x, self.P,
            np.ascontiguousarray(g, dtype=float), np.ascontiguousarray(a, dtype=float),
            1.0 / self.rate_hz,
            _zl.ZuptModel(self.step_n, self.flags, self.gm_of, self.tau, self.q, self.r_var),
            self.hist_x, self.hist_s,
            _zl.TruthModel(self.truth is not None, self.c, self.q_true, self.tau_true,
                           self.r_true))
        self.k = int(self.counters[1]) * self.step_n
        if status != _zl.OK:
            raise FilterDiverged(f"zero-velocity filter: covariance not positive at "
                                 f"{self.time_s:.1f} s")

    def errors(self) -> tuple[ImuErrors, ImuErrors]:
        """The constant sensor errors: estimate and 1-sigma."""
        return (em.state_to_errors(self.x[:em.N_STATES]),
                em.state_to_errors(np.sqrt(np.diag(self.P)[:em.N_STATES])))

    def instability(self) -> dict:
        """The Gauss-Markov states at ``time_s``: estimate and 1-sigma, report units."""
        out = {}
        for name, idx in self.gm.items():
            scale = UG_MPS2 if name == ACC_GM else DEG_H
            unit = "accel_bias_ug" if name == ACC_GM else "gyro_drift_deg_h"
            sd = np.sqrt(np.diag(self.P)[idx])
            out[unit] = {"estimate": dict(zip("xyz", (self.x[idx] / scale).tolist())),
                         "sigma": dict(zip("xyz", (sd / scale).tolist()))}
        return out

    def true_sigma(self) -> tuple[ImuErrors, ImuErrors]:
        """Truth-model analysis: 1-sigma of the actual error of the constant estimates
        against (constant truth, constant + Gauss-Markov state at ``time_s``)."""
        if self.truth is None:
            raise ValueError("true_sigma() needs the filter built with truth=...")
        m = N_TRUTH
        sel = np.zeros((em.N_STATES, m + self.n))
        sel[:, :em.N_STATES] = np.eye(em.N_STATES)
        sel[:, m:m + em.N_STATES] -= np.eye(em.N_STATES)
        const = np.sqrt(np.diag(sel @ self.c @ sel.T))
        sel[em.ACC_BIAS, 30:33] = np.eye(3)
        sel[em.GYRO_DRIFT, 33:36] = np.eye(3)
        now = np.sqrt(np.diag(sel @ self.c @ sel.T))
        return em.state_to_errors(const), em.state_to_errors(now)
