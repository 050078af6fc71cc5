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
import math
from typing import Any

import numpy as np

from bench import pathfile
from bench.contracts import ChainHooks
from bench.errors import ConfigError
from bench.nav import error_model as em
from bench.nav import trapezoid
from bench.nav.attitude import ARCSEC, DEG
from bench.nav.earth import UG_MPS2
from bench.nav.zupt_filter import ZuptFilter, ZuptNoise
from bench.path import Path, Step
from bench.settings import of
from bench.settings.procedures import AUTO, Calibration19Pos
from bench.settings.sections import Disturbance
from drivers.imu.base import ImuBatch
from drivers.table.base import Axis

NAME = "calibration-19pos"
DESCRIPTION = "reference 19-position systematic calibration, Kalman filter on static velocity"
SETTINGS = Calibration19Pos  # [procedure.calibration-19pos]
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


# zero-velocity noise with no survey of the base: a navigation-grade IMU on a lab bench
HARDWARE_ZERO_VELOCITY_SIGMA_MPS = 0.002
# least zero-velocity noise: ten times the velocity quantum of the IMU codecs (at most
# 1e-6 m/s, remainder carried: wire-protocols.md), which is all a motionless base adds
# to the measured velocity; the filter's 1-sigma is within 0.1 % of its limit there
ZERO_VELOCITY_FLOOR_MPS = 1e-5


def base_velocity_rms_mps(dist: Disturbance) -> float:
    """RMS velocity of the IMU on the base in the dwells: the vibration's 3-D rms and the
    sway's angular rate times the lever arm (sinusoids: amplitude^2 / 2), at least the
    floor."""
    lever = float(np.linalg.norm(np.asarray(dist.lever_arm_m, float)))
    var = dist.vibration_rms_mps ** 2
    for a, t in zip(dist.sway_amplitude_deg.values(), dist.sway_period_s.values()):
        var += (math.radians(a) * 2.0 * math.pi / t * lever) ** 2 / 2.0
    return max(math.sqrt(var), ZERO_VELOCITY_FLOOR_MPS)


def settings(cfg: object) -> dict[str, Any]:
    """The validated ``[procedure.calibration-19pos]`` as a dict of its keys, "auto" (-1)
    zero-velocity noise replaced by the base's velocity (``[sim.disturbance]``; on
    hardware without one, a lab bench's)."""
    s = of(cfg)
    out = s.procedure.calibration_19pos.model_dump()
    if out["zero_velocity_sigma_mps"] == AUTO:
        dist = s.sim.disturbance
        out["zero_velocity_sigma_mps"] = HARDWARE_ZERO_VELOCITY_SIGMA_MPS if dist is None \
            else base_velocity_rms_mps(dist)
    return out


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


def generate_path(cfg: object) -> Path:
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


def build_path(cfg: object) -> Path:
    """The 19-position part (``path_file``, the shipped file or the generator), then,
    with compare_with = self-calibration, homing and the self-calibration path."""
    cfg = of(cfg)
    s = settings(cfg)
    own = pathfile.path_for(cfg, NAME, PATH_FILE, generate_path,
                            {k: SETTINGS.model_fields[k].default for k in PATH_KEYS})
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


class Filter19(ZuptFilter):
    """The zero-velocity filter (bench/nav/zupt_filter.py) on the 19-position part of the
    path: updates in the dwells, the noise model from the settings."""

    def __init__(self, cfg: object, path: Path, t0_s: float, cal_end_s: float,
                 rate_hz: float, **kw) -> None:
        s = settings(cfg)
        site = of(cfg).site
        i0 = int(round(t0_s * rate_hz))
        i_end = int(round(cal_end_s * rate_hz))
        n_steps = max(0, (i_end - i0) // KF_SAMPLES) + 1
        t_steps = (i0 + KF_SAMPLES * np.arange(1, n_steps + 1)) / rate_hz
        noise = ZuptNoise(arw_deg_rt_h=s["gyro_arw_deg_rt_h"],
                          vrw_ug_rt_hz=s["accel_vrw_ug_rt_hz"],
                          zupt_sigma_mps=s["zero_velocity_sigma_mps"],
                          gyro_instability_deg_h=s["gyro_bias_instability_deg_h"],
                          accel_instability_ug=s["accel_bias_instability_ug"],
                          tau_s=s["bias_tau_s"])
        coarse_s = min(60.0, s["first_dwell_s"] - START_SETTLE_S - 2.0)
        super().__init__(site.latitude_deg * DEG, site.longitude_deg * DEG, site.height_m,
                         rate_hz,
                         static_mask(path, t_steps, cal_end_s), noise,
                         int(round(coarse_s * rate_hz)), KF_SAMPLES, i0 / rate_hz, **kw)
        self.path, self.i0, self.i_end, self.cal_end_s = path, i0, i_end, cal_end_s

    def history(self) -> dict:
        steps = min(int(self.counters[1]), self.hist_x.shape[0])
        if steps == 0:
            return {}
        x, s = self.hist_x[:steps], self.hist_s[:steps]
        est, sig, units = {}, {}, {}
        conv: tuple[tuple[int, str, float, str], ...] = tuple(
            (i, f"V{c}", 1 / UG_MPS2, "accel bias, ug") for i, c in enumerate("xyz"))
        conv += tuple((6 + i, f"dKg{c}", 1e6, "gyro scale factor, ppm") for i, c in
                      enumerate("xyz"))
        conv += tuple((9 + i, f"dKg{c}", 1 / ARCSEC, "gyro misalignment, arcsec") for i, c in
                      enumerate(("xy", "xz", "yx", "yz", "zx", "zy")))
        for i, name, scale, unit in conv:
            est[name], sig[name] = x[:, i] * scale, s[:, i] * scale
            units[name] = unit
        t_s = self.t0_s + self.step_n * np.arange(1, steps + 1) / self.rate_hz
        return {"time_s": t_s, "estimates": est, "sigma": sig,
                "units": units}


class Chain(ChainHooks):
    """The 19-position filter on its part of the path, then (optionally) self-calibration
    on the following part, fed with its own IMU time (index shifted to its start)."""

    def __init__(self, cfg: object) -> None:
        cfg = of(cfg)
        self.cfg = cfg
        self.s = settings(cfg)
        self.path = build_path(cfg)
        self.rate_hz = float(of(cfg).imu.rate_hz)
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
        return {"phase": "19-position calibration", "time_s": f.time_s,
                "gyro_scale_factor_sigma_ppm": sig.gyro_scale_factor_ppm.tolist(),
                "accel_bias_sigma_ug": sig.accel_bias_ug.tolist()}

    def result(self) -> dict:
        est, sig = self.filter.errors()
        d, ds = est.to_dict(), sig.to_dict()
        cal = dict(d)
        cal["sigma"] = ds
        cal["refers_to"] = dict.fromkeys(d, "constant")
        out = {"calibration": cal, "compensation": d,
               "filter_states": list(em.NAMES) + [
                   f"{name}_{c}" for name in self.filter.gm for c in "xyz"]}
        inst = self.filter.instability()
        if inst:
            out["bias_instability"] = {"time_s": self.filter.time_s, **inst}
        if self.sc_chain is not None:
            other = self.sc_chain.result()
            out["self_calibration"] = other
            out["agreement_bounds"] = dict(AGREEMENT)
            out["agreement"] = agreement(cal, other.get("calibration") or {}, self.s)
        return out

    def history(self) -> dict:
        out = {"calibration_19pos": self.filter.history()}
        if self.sc_chain is not None:
            h = self.sc_chain.history()
            if isinstance(h, dict) and h:
                out["self_calibration"] = h
        return out


def agreement(ref: dict, other: dict, s: dict) -> dict:
    """Table 7, like with like: both as estimates of the constant errors.

    The two calibrations are independent runs, so the difference of two estimates of
    the same constant has 1-sigma sqrt(sigma_ref^2 + sigma_other^2). An estimate that
    refers to the constant plus the bias-instability state at some time (``refers_to``)
    carries that state's stationary 1-sigma (the sensor's data sheet) on top of its own
    as an estimate of the constant.
    """
    inst = {"accel_bias_ug": s["accel_bias_instability_ug"],
            "gyro_drift_deg_h": s["gyro_bias_instability_deg_h"]}
    diffs: dict[str, dict[str, float]] = {}
    sig: dict[str, dict[str, float]] = {}
    norm: dict[str, dict[str, float]] = {}
    for key in AGREEMENT:
        if not isinstance(other.get(key), dict) or not isinstance(ref.get(key), dict):
            continue
        extra = inst.get(key, 0.0) \
            if (other.get("refers_to") or {}).get(key, "constant") != "constant" else 0.0
        diffs[key], sig[key], norm[key] = {}, {}, {}
        for c in other[key]:
            if c not in ref[key]:
                continue
            d = float(other[key][c]) - float(ref[key][c])
            sd = math.sqrt(float(ref["sigma"][key][c]) ** 2
                           + float(other["sigma"][key][c]) ** 2 + extra ** 2)
            diffs[key][c], sig[key][c], norm[key][c] = d, sd, d / sd
    return {"difference": diffs, "sigma": sig, "difference_over_sigma": norm,
            "within_bounds": all(abs(v) <= AGREEMENT[k] for k, comp in diffs.items()
                                 for v in comp.values()),
            "within_3_sigma": all(abs(v) <= 3.0 for comp in norm.values()
                                  for v in comp.values())}


def make_chain(cfg: dict) -> Chain:
    return Chain(cfg)
