"""calibration-19pos: the reference 19-position systematic calibration (method.md, Table 7).

Path (sensor-frame turns of 90 deg, 9 s each): Y+ x3, Y- x3, Z+, X+ x3, X- x3, Z+ x2,
Z- x3; dwells 70 s before and after the first turn, 20 s before and after each other.
Realised on our dual-axis gimbal (conventions.md, C_r^b = R_x(outer) R_y(inner)):

- start attitude (1, -91, -91) deg: IMU x down, y west, z north. On the base at about
  (1, 0.5, 0.2) deg that is gimbal (inner 90, outer -90), reached before the first dwell;
- a turn about the sensor y is an inner turn (the inner axis is r's y at any angle);
- a turn about the sensor x is an outer turn with the inner axis at 0 (outer axis = +x_r)
  or 180 deg (outer axis = -x_r, so the motor turns the other way);
- a turn about the sensor z is an outer turn with the inner axis at +90 (outer axis =
  +z_r) or -90 deg;
- where the inner angle does not suit the next turn, one transfer turn of the inner
  axis by 90 deg (itself a Y turn, same 9 s and dwells) is inserted: two in all, so the
  path has 20 turns and lasts 1080 s instead of about 982 s.

Processing: a closed-loop error-state Kalman filter over the strapdown (vertical channel
free), 30 states of bench/nav/error_model.py (attitude, velocity, position, accelerometer
bias, gyro drift, gyro scale factor and misalignment, accelerometer scale factor and
misalignment), zero-velocity updates in the dwells and propagation through the turns.
With ``compare_with = "self-calibration"`` the self-calibration path follows on the same
sensor and its chain runs on those samples, for Table 7.
"""

from __future__ import annotations

import importlib

import numpy as np

from bench import pathfile
from bench.contracts import ChainHooks
from bench.errors import ConfigError, FilterDiverged
from bench.nav import error_model as em
from bench.nav import trapezoid
from bench.nav.attitude import ARCSEC, DEG, rotvec_to_dcm
from bench.nav.coarse import coarse_align
from bench.nav.imu_errors import DEG_H, ImuErrors
from bench.nav.strapdown import NavState, navigate
from bench.path import Path, Step
from drivers.imu.base import ImuBatch
from drivers.table.base import Axis

NAME = "calibration-19pos"
DESCRIPTION = "reference 19-position systematic calibration, Kalman filter on static velocity"
SETTINGS = {
    "turn_s": (9.0, (3.0, 120.0), "time of each 90 deg turn"),
    "accel_deg_s2": (20.0, (1.0, 1000.0), "turn acceleration"),
    "first_dwell_s": (70.0, (10.0, 3600.0), "dwell before and after the first turn"),
    "dwell_s": (20.0, (2.0, 3600.0), "dwell before and after each other turn"),
    "setup_rate_deg_s": (20.0, (0.1, 1000.0), "rate of the move to the start attitude"),
    "arw_deg_rth": (0.0005, (0.0, 1.0), "filter gyro angle random walk"),
    "vrw_ug_rhz": (10.0, (0.0, 1e4), "filter accelerometer white noise"),
    "zupt_sigma_mps": (0.002, (1e-6, 1.0), "zero-velocity measurement noise"),
    "gyro_bias_instability_deg_h": (0.003, (0.0, 1.0), "filter gyro drift instability "
                                    "(first-order Gauss-Markov sigma)"),
    "accel_bias_instability_ug": (5.0, (0.0, 1e3), "filter accelerometer bias instability "
                                  "(first-order Gauss-Markov sigma)"),
    "bias_tau_s": (300.0, (1.0, 1e6), "correlation time of the bias instability"),
    "compare_with": ("self-calibration", ("self-calibration", "none"),
                     "run self-calibration on the same sensor afterwards (Table 7)"),
    "path_file": pathfile.PATH_FILE_SETTING,
}
PATH_FILE = "calibration-19pos.toml"
PATH_KEYS = ("turn_s", "accel_deg_s2", "first_dwell_s", "dwell_s", "setup_rate_deg_s")
SETUP, CALIBRATION, SAME_SENSOR = "setup", "19-position calibration", \
    "self-calibration (same sensor)"
SEQUENCE = ("Y+",) * 3 + ("Y-",) * 3 + ("Z+",) + ("X+",) * 3 + ("X-",) * 3 + ("Z+",) * 2 \
    + ("Z-",) * 3
START_GIMBAL_DEG = (90.0, -90.0)
KF_SAMPLES = 20       # filter step, samples
SETTLE_S = 2.0        # dwell time after a turn before zero-velocity updates resume
START_SETTLE_S = 5.0  # rest after the set-up moves before the coarse window opens (on
                      # the wire a move ends a few tenths of a second after its plan,
                      # and gyrocompassing over a window that has any motion fails)
AGREEMENT = {"accel_bias_ug": 8.0, "gyro_scale_factor_ppm": 3.0,
             "gyro_misalignment_arcsec": 5.0}


def settings(cfg: dict) -> dict:
    given = ((cfg.get("procedure") or {}).get(NAME) or {})
    return {k: given.get(k, v[0]) for k, v in SETTINGS.items()}


def _rate(turn_s: float, accel: float, distance: float = 90.0) -> float:
    try:
        return trapezoid.cruise_rate_deg_s(distance, turn_s, accel)
    except ValueError:
        raise ConfigError(f"procedure.{NAME}.turn_s={turn_s:g} s is too short for 90 deg at "
                          f"{accel:g} deg/s^2: expected >= "
                          f"{trapezoid.min_duration_s(distance, accel):.3g} s") from None


def gimbal_turns(sequence: tuple[str, ...] = SEQUENCE,
                 start_deg: tuple[float, float] = START_GIMBAL_DEG
                 ) -> list[tuple[str, Axis, float]]:
    """(label, axis, motor deg) of each turn, transfer turns labelled 'transfer Y'."""
    inner = start_deg[0]
    out = []
    for code in sequence:
        sign = 1.0 if code[1] == "+" else -1.0
        if code[0] == "Y":
            out.append((code, Axis.INNER, 90.0 * sign))
            inner += 90.0 * sign
            continue
        want = (0.0, 180.0) if code[0] == "X" else (90.0, 270.0)
        if round(inner % 360.0) not in want:
            step = -90.0 if (inner - 90.0) % 360.0 in want else 90.0
            out.append(("transfer Y", Axis.INNER, step))
            inner += step
        axis_sign = 1.0 if round(inner % 360.0) == want[0] else -1.0
        out.append((code, Axis.OUTER, 90.0 * sign * axis_sign))
    return out


def generate_path(cfg: dict) -> Path:
    """The 19-position part (set-up moves, then the turns and dwells) from the settings."""
    s = settings(cfg)
    rate = _rate(s["turn_s"], s["accel_deg_s2"])
    acc = s["accel_deg_s2"]
    steps, phases = [], []
    t = 0.0
    for axis, angle in zip((Axis.INNER, Axis.OUTER), START_GIMBAL_DEG):
        st = Step(t, axis, "move_to", angle, s["setup_rate_deg_s"], acc)
        steps.append(st)
        t += st.duration_s()
    phases.append((0.0, t, SETUP))
    t0 = t
    for k, (label, axis, d) in enumerate(gimbal_turns()):
        t += s["first_dwell_s"] if k == 0 else s["dwell_s"]
        steps.append(Step(t, axis, "move_by", d, rate, acc))
        t += s["turn_s"]
        t += s["first_dwell_s"] if k == 0 else s["dwell_s"]
        del label
    phases.append((t0, t, CALIBRATION))
    return Path(NAME, t, steps, phases)


def build_path(cfg: dict) -> Path:
    """The 19-position part (``path_file``, the shipped file or the generator), then,
    with compare_with = self-calibration, homing and the self-calibration path."""
    s = settings(cfg)
    own = pathfile.path_for(cfg, NAME, PATH_FILE, generate_path,
                            {k: SETTINGS[k][0] for k in PATH_KEYS})
    names = [ph for _, _, ph in own.phases]
    if SETUP not in names or CALIBRATION not in names:
        raise ConfigError(f"procedure.{NAME}: path {own.name!r} needs phases named "
                          f"{SETUP!r} and {CALIBRATION!r}, got {names}")
    steps, phases, t = list(own.steps), list(own.phases), own.duration_s
    acc = s["accel_deg_s2"]
    if s["compare_with"] == "self-calibration":
        end = own.final_angles_deg()
        home = [Step(t, Axis.OUTER, "move_to", 0.0, s["setup_rate_deg_s"], acc)]
        t_h = t + home[0].duration_s(end[1])
        home.append(Step(t_h, Axis.INNER, "move_to", 0.0, s["setup_rate_deg_s"], acc))
        t_sc = t_h + home[1].duration_s(end[0]) + 1.0
        steps += home
        sc = importlib.import_module("procedures.self_calibration").build_path(cfg)
        steps += [Step(x.at_s + t_sc, x.axis, x.command, x.value_deg, x.max_rate_deg_s,
                       x.max_accel_deg_s2) for x in sc.steps]
        phases.append((t_sc, t_sc + sc.duration_s, SAME_SENSOR))
        t = t_sc + sc.duration_s
    return Path(NAME, t, steps, phases)


def gimbal_end() -> tuple[float, float]:
    inner, outer = START_GIMBAL_DEG
    for _, axis, d in gimbal_turns():
        if axis is Axis.INNER:
            inner += d
        else:
            outer += d
    return inner, outer


def static_mask(path: Path, t_s: np.ndarray, cal_end_s: float) -> np.ndarray:
    """True where both axes have been at rest for SETTLE_S (zero-velocity updates)."""
    ri, ro = path.rates_deg_s(t_s)
    moving = (np.abs(ri) > 0) | (np.abs(ro) > 0)
    ri2, ro2 = path.rates_deg_s(np.clip(t_s - SETTLE_S, 0, None))
    moving |= (np.abs(ri2) > 0) | (np.abs(ro2) > 0)
    return ~moving & (t_s <= cal_end_s)


class Filter19:
    """Closed-loop 30-state error Kalman filter over the strapdown, ZUPT in the dwells."""

    def __init__(self, cfg: dict, path: Path, t0_s: float, cal_end_s: float,
                 rate_hz: float) -> None:
        s = settings(cfg)
        site = cfg.get("site") or {}
        self.lat = float(site.get("latitude_deg", 39.9)) * DEG
        self.lon = float(site.get("longitude_deg", 116.4)) * DEG
        self.h = float(site.get("height_m", 50.0))
        self.path, self.rate_hz = path, float(rate_hz)
        self.dt = KF_SAMPLES / self.rate_hz
        self.i0 = int(round(t0_s * self.rate_hz))
        self.i_end = int(round(cal_end_s * self.rate_hz))
        self.cal_end_s = cal_end_s
        self.coarse_n = int(round(min(60.0, s["first_dwell_s"] - START_SETTLE_S - 2.0)
                                  * self.rate_hz))
        self.q_phi = (s["arw_deg_rth"] * DEG / 60.0) ** 2
        self.q_dv = (s["vrw_ug_rhz"] * 9.80665e-6) ** 2
        self.r_zupt = s["zupt_sigma_mps"] ** 2
        # Gauss-Markov biases as random walks over the path: driving noise 2 sigma^2 / tau
        tau = float(s["bias_tau_s"])
        self.q_eps = 2.0 * (s["gyro_bias_instability_deg_h"] * DEG_H) ** 2 / tau
        self.q_ba = 2.0 * (s["accel_bias_instability_ug"] * 9.80665e-6) ** 2 / tau
        sig0 = np.concatenate([[30 * ARCSEC, 0.5 * DEG, 30 * ARCSEC], [0.01] * 3,
                               [1.0 / 6.4e6, 1.0, 1.0 / 6.4e6], [200 * 9.80665e-6] * 3,
                               [0.05 * DEG_H] * 3, [300e-6] * 3, [100 * ARCSEC] * 6,
                               [300e-6] * 3, [100 * ARCSEC] * 3])
        self.P = np.diag(sig0 ** 2)
        # zero-velocity update or not, at the end of every filter step (path is known)
        n_steps = max(0, (self.i_end - self.i0) // KF_SAMPLES) + 1
        t_steps = (self.i0 + KF_SAMPLES * np.arange(1, n_steps + 1)) / self.rate_hz
        self._static = static_mask(path, t_steps, cal_end_s)
        self.x = np.zeros(em.N_STATES)
        self.state: NavState | None = None
        self._g: list[np.ndarray] = []
        self._a: list[np.ndarray] = []
        self._n = 0
        self.k = 0          # samples processed by the filter
        self.hist_t: list[float] = []
        self.hist_x: list[np.ndarray] = []
        self.hist_s: list[np.ndarray] = []

    def feed(self, g: np.ndarray, a: np.ndarray) -> None:
        """Increments of consecutive samples from index i0 on (calibration part only)."""
        self._g.append(g)
        self._a.append(a)
        self._n += g.shape[0]
        if self.state is None:
            if self._n < self.coarse_n:
                return
            gg, aa = np.concatenate(self._g), np.concatenate(self._a)
            # i0 coarse alignment over the first dwell: on a swaying base the mean gyro
            # rate of a static gyrocompass holds sway rate comparable to Earth rate (a
            # heading tens of degrees off); the i0 method integrates the sway away. Its
            # C_r0^i0 is C_r^n at the window's start, where the navigation starts.
            c_rn = coarse_align(gg[:self.coarse_n], aa[:self.coarse_n], self.rate_hz,
                                self.lat, self.h).c_r0_i0
            self.state = NavState.at_rest(c_rn, self.lat, self.lon, self.h)
        if self._n < KF_SAMPLES:
            return
        g, a = np.concatenate(self._g), np.concatenate(self._a)
        m = (self._n // KF_SAMPLES) * KF_SAMPLES
        for j in range(0, m, KF_SAMPLES):
            self._step(g[j:j + KF_SAMPLES], a[j:j + KF_SAMPLES])
        self._g, self._a = [g[m:]], [a[m:]]
        self._n -= m

    def _step(self, g: np.ndarray, a: np.ndarray) -> None:
        st0 = self.state
        assert st0 is not None  # coarse-aligned in feed
        self.state, traj = navigate(st0, g, a, self.rate_hz, hold_height=False,
                                    record_every=KF_SAMPLES // 2)
        c_mid = traj.c_rn(1)
        F = em.system_matrix(c_mid, g.sum(0) / self.dt, a.sum(0) / self.dt,
                             0.5 * (st0.vel_n + self.state.vel_n), st0.lat_rad, st0.height_m)
        phi = em.discrete_transition(F, self.dt, order=2)
        self.x = phi @ self.x
        self.P = phi @ self.P @ phi.T
        self.P[0:3, 0:3] += np.eye(3) * self.q_phi * self.dt
        self.P[3:6, 3:6] += np.eye(3) * self.q_dv * self.dt
        self.P[9:12, 9:12] += np.eye(3) * self.q_ba * self.dt
        self.P[12:15, 12:15] += np.eye(3) * self.q_eps * self.dt
        self.k += KF_SAMPLES
        t = (self.i0 + self.k) / self.rate_hz
        if self._static[self.k // KF_SAMPLES - 1]:
            self._zupt()
        self.hist_t.append(t)
        self.hist_x.append(self.x[9:].copy())
        self.hist_s.append(np.sqrt(np.diag(self.P)[9:]))

    def _zupt(self) -> None:
        assert self.state is not None  # coarse-aligned in feed
        z = self.state.vel_n - self.x[3:6]
        ph = self.P[:, 3:6]
        s = self.P[3:6, 3:6] + np.eye(3) * self.r_zupt
        gain = np.linalg.solve(s, ph.T).T
        self.x = self.x + gain @ z
        ikh = np.eye(em.N_STATES)
        ikh[:, 3:6] -= gain
        self.P = ikh @ self.P @ ikh.T + gain @ (self.r_zupt * gain.T)
        if not np.all(np.isfinite(self.P)) or np.min(np.diag(self.P)) <= 0:
            raise FilterDiverged(f"{NAME}: covariance not positive at "
                                 f"{(self.i0 + self.k) / self.rate_hz:.1f} s")
        # closed loop: correct the navigation and zero the navigation error states
        st = self.state
        st.c_rn = rotvec_to_dcm(self.x[0:3]) @ st.c_rn
        st.vel_n = st.vel_n - self.x[3:6]
        st.lat_rad -= self.x[6]
        st.height_m -= self.x[7]
        st.lon_rad -= self.x[8]
        self.x[0:9] = 0.0

    def errors(self) -> tuple[ImuErrors, ImuErrors]:
        return em.state_to_errors(self.x), em.state_to_errors(np.sqrt(np.diag(self.P)))

    def history(self) -> dict:
        if not self.hist_t:
            return {}
        x, s = np.array(self.hist_x), np.array(self.hist_s)
        names, units, est, sig = [], {}, {}, {}
        conv: tuple[tuple[int, str, float, str], ...] = (
            (0, "Vx", 1 / 9.80665e-6, "accel bias, ug"), (1, "Vy", 1 / 9.80665e-6, ""),
            (2, "Vz", 1 / 9.80665e-6, ""))
        conv += tuple((6 + i, f"dKg{c}", 1e6, "gyro scale factor, ppm") for i, c in
                      enumerate("xyz"))
        conv += tuple((9 + i, f"dKg{c}", 1 / ARCSEC, "gyro misalignment, arcsec") for i, c in
                      enumerate(("xy", "xz", "yx", "yz", "zx", "zy")))
        for i, name, scale, unit in conv:
            names.append(name)
            est[name], sig[name] = x[:, i] * scale, s[:, i] * scale
            units[name] = unit or "accel bias, ug"
        return {"time_s": np.array(self.hist_t), "estimates": est, "sigma": sig,
                "units": units}



class Chain(ChainHooks):
    """The 19-position filter on its part of the path, then (optionally) self-calibration
    on the following part, fed with its own IMU time (index shifted to its start)."""

    def __init__(self, cfg: dict) -> None:
        self.cfg = cfg
        self.s = settings(cfg)
        self.path = build_path(cfg)
        self.rate_hz = float((cfg.get("imu") or {}).get("rate_hz", 200))
        span = {ph: (a, b) for a, b, ph in self.path.phases}
        setup_end, cal_end = span[SETUP][1], span[CALIBRATION][1]
        self.filter = Filter19(cfg, self.path, setup_end + START_SETTLE_S, cal_end,
                               self.rate_hz)
        self.sc_chain = None
        self.sc_start_index = None
        if self.s["compare_with"] == "self-calibration":
            self.sc_start_index = int(round(span[SAME_SENSOR][0] * self.rate_hz))
            self.sc_chain = importlib.import_module("procedures.self_calibration").make_chain(cfg)

    def feed(self, batch: ImuBatch) -> None:
        f = self.filter
        sel = (batch.index >= f.i0) & (batch.index < f.i_end)
        if np.any(sel):
            f.feed(batch.dtheta_rad[sel], batch.dv_mps[sel])
        if self.sc_chain is not None:
            sel = batch.index >= self.sc_start_index
            if np.any(sel):
                part = batch.select(sel)
                part.index = part.index - self.sc_start_index
                self.sc_chain.feed(part)

    def live(self) -> dict:
        f = self.filter
        if f.k == 0:
            return {"phase": "setup / coarse alignment"}
        est, sig = f.errors()
        return {"phase": "19-position calibration", "time_s": (f.i0 + f.k) / self.rate_hz,
                "gyro_scale_factor_sigma_ppm": sig.gyro_scale_factor_ppm.tolist(),
                "accel_bias_sigma_ug": sig.accel_bias_ug.tolist()}

    def result(self) -> dict:
        est, sig = self.filter.errors()
        d, ds = est.to_dict(), sig.to_dict()
        cal = dict(d)
        cal["sigma"] = ds
        out = {"calibration": cal, "compensation": d,
               "filter_states": list(em.NAMES)}
        if self.sc_chain is not None:
            other = self.sc_chain.result()
            out["self_calibration"] = other
            out["agreement_bounds"] = dict(AGREEMENT)
            oc = other.get("calibration") or {}
            diffs = {}
            for key in AGREEMENT:
                if isinstance(oc.get(key), dict):
                    diffs[key] = {c: float(oc[key][c]) - float(d[key][c]) for c in oc[key]
                                  if c in d[key]}
            out["agreement"] = {"difference": diffs, "within_bounds": all(
                abs(v) <= AGREEMENT[k] for k, comp in diffs.items() for v in comp.values())}
        return out

    def history(self) -> dict:
        out = {"calibration_19pos": self.filter.history()}
        if self.sc_chain is not None:
            h = self.sc_chain.history()
            if isinstance(h, dict) and h:
                out["self_calibration"] = h
        return out


def make_chain(cfg: dict) -> Chain:
    return Chain(cfg)
