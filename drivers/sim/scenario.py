"""Simulation settings: named scenarios (TOML) merged with the run's config, validated.

A scenario file has the shape of a config (sections ``site``, ``imu``, ``sim``), see
``drivers/sim/scenarios/*.toml``. ``SimSettings.from_config(cfg)`` takes the resolved
config of cli.md, loads ``cfg["sim"]["scenario"]`` (default ``paper``) and lets every key
given in ``cfg`` override the scenario's; ``[sim.imu_errors]`` replaces the scenario's
errors as a whole. Keys this module defines (units in the names):

``[sim.noise]``: ``gyro_arw_deg_rt_h`` (angle random walk), ``accel_white_ug_rt_hz``
(velocity random walk), ``gyro_bias_instability_deg_h`` / ``accel_bias_instability_ug``
(steady-state sigma of a first-order Gauss-Markov bias with correlation time
``bias_tau_s``), ``gyro_quantum_rad`` / ``accel_quantum_mps`` (output quantisation with the
remainder carried to the next sample; 0 = off; for the direct transport only, the wire
codecs quantise themselves).

``[sim.disturbance]``: ``sway_amplitude_deg`` and ``sway_period_s`` as ``{roll, pitch,
yaw}``, ``vibration_rms_mps`` (3-D rms base velocity, a seeded sum of
``vibration_components`` sinusoids per axis with frequencies uniform in
``vibration_band_hz``), ``lever_arm_m`` (sway centre to IMU, b frame, m).

``[sim]`` also takes ``seed``, ``attitude`` ({heading,pitch,roll}_deg) and
``quadrature_nodes`` (Gauss-Legendre nodes per sub-interval, 2..8; the scenario sets it).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench.nav.imu_errors import ImuErrors
from drivers.table.base import AxisLimits

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

SCENARIO_DIR = Path(__file__).parent / "scenarios"
SCENARIOS = ("paper", "realistic", "disturbed", "lab")
SWAY_KEYS = ("roll", "pitch", "yaw")
NOISE_KEYS = ("gyro_arw_deg_rt_h", "accel_white_ug_rt_hz", "gyro_bias_instability_deg_h",
              "accel_bias_instability_ug", "bias_tau_s", "gyro_quantum_rad", "accel_quantum_mps")
DISTURBANCE_KEYS = ("sway_amplitude_deg", "sway_period_s", "vibration_rms_mps",
                    "vibration_band_hz", "vibration_components", "lever_arm_m")
ATTITUDE_KEYS = ("heading_deg", "pitch_deg", "roll_deg")


def load_scenario(name: str) -> dict:
    """The scenario's settings as a config-shaped dict. Unknown name -> ValueError."""
    if name not in SCENARIOS:
        raise ValueError(f"sim.scenario={name!r} is unknown, expected one of {list(SCENARIOS)}")
    with open(SCENARIO_DIR / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and key != "imu_errors":
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _num(section: dict, key: str, where: str, lo: float = -math.inf, hi: float = math.inf,
         lo_open: bool = False) -> float:
    value = section[key]
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}.{key}={value!r} is not a number") from None
    ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and x <= hi
    if not ok:
        left = "(" if lo_open else "["
        raise ValueError(f"{where}.{key}={value!r} is outside the range {left}{lo:g}, {hi:g}]")
    return x


def _check_keys(section: dict, allowed: tuple[str, ...], where: str) -> None:
    unknown = sorted(set(section) - set(allowed))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}, expected {list(allowed)}")


def _triple(section: dict, key: str, where: str, lo: float, lo_open: bool = False) -> np.ndarray:
    value = section[key]
    if isinstance(value, dict):
        _check_keys(value, SWAY_KEYS, f"{where}.{key}")
        value = {k: value.get(k, 0.0) for k in SWAY_KEYS}
        return np.array([_num(value, k, f"{where}.{key}", lo, lo_open=lo_open)
                         for k in SWAY_KEYS])
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ValueError(f"{where}.{key}={value!r} needs 3 values (roll, pitch, yaw)")
    return np.array([_num({key: v}, key, where, lo, lo_open=lo_open) for v in value])


@dataclass
class SimSettings:
    """Everything the simulated world needs, in the units of the names."""

    scenario: str = "paper"
    rate_hz: float = 200.0
    latitude_deg: float = 39.9
    longitude_deg: float = 116.4
    height_m: float = 50.0
    heading_deg: float = 1.0
    pitch_deg: float = 0.5
    roll_deg: float = 0.2
    errors: ImuErrors = field(default_factory=ImuErrors)
    gyro_arw_deg_rt_h: float = 0.0
    accel_white_ug_rt_hz: float = 0.0
    gyro_bias_instability_deg_h: float = 0.0
    accel_bias_instability_ug: float = 0.0
    bias_tau_s: float = 300.0
    gyro_quantum_rad: float = 0.0
    accel_quantum_mps: float = 0.0
    sway_amplitude_deg: np.ndarray = field(default_factory=lambda: np.zeros(3))  # roll,pitch,yaw
    sway_period_s: np.ndarray = field(default_factory=lambda: np.array([7.0, 9.0, 12.0]))
    vibration_rms_mps: float = 0.0
    vibration_band_hz: tuple[float, float] = (2.0, 20.0)
    vibration_components: int = 8
    lever_arm_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    seed: int = 1
    quadrature_nodes: int = 4
    table_limits: AxisLimits = field(default_factory=AxisLimits)  # hardware maxima
    inner_travel_deg: tuple[float, float] | None = None  # None: table_limits.travel_deg
    outer_travel_deg: tuple[float, float] | None = None

    def axis_limits(self, axis: int) -> AxisLimits:
        """Hardware limits of axis 1 (inner) or 2 (outer), with that axis' travel."""
        travel = self.inner_travel_deg if int(axis) == 1 else self.outer_travel_deg
        lim = self.table_limits
        return AxisLimits(lim.max_rate_deg_s, lim.max_accel_deg_s2,
                          travel if travel is not None else lim.travel_deg)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def has_noise(self) -> bool:
        return any(v > 0 for v in (self.gyro_arw_deg_rt_h, self.accel_white_ug_rt_hz,
                                   self.gyro_bias_instability_deg_h,
                                   self.accel_bias_instability_ug))

    @classmethod
    def from_config(cls, cfg: dict | None = None) -> SimSettings:
        """Scenario defaults overridden by the config's site / imu / table / sim keys."""
        cfg = cfg or {}
        sim_cfg = cfg.get("sim", {}) or {}
        name = sim_cfg.get("scenario", "paper")
        merged = _merge(load_scenario(name), {k: v for k, v in cfg.items()
                                              if k in ("site", "imu", "table", "sim")})
        site, imu = merged.get("site", {}), merged.get("imu", {})
        table, sim = merged.get("table", {}) or {}, merged.get("sim", {})
        s = cls(scenario=name)
        s.latitude_deg = _num(site, "latitude_deg", "site", -90.0, 90.0)
        s.longitude_deg = _num(site, "longitude_deg", "site", -180.0, 360.0)
        s.height_m = _num(site, "height_m", "site", -1000.0, 10000.0)
        s.rate_hz = _num(imu, "rate_hz", "imu", 100.0, 1000.0)
        att = sim.get("attitude", {})
        _check_keys(att, ATTITUDE_KEYS, "sim.attitude")
        s.heading_deg = _num(att, "heading_deg", "sim.attitude", -360.0, 360.0)
        s.pitch_deg = _num(att, "pitch_deg", "sim.attitude", -90.0, 90.0)
        s.roll_deg = _num(att, "roll_deg", "sim.attitude", -180.0, 180.0)
        s.errors = ImuErrors.from_config(sim.get("imu_errors", {}))
        noise = sim.get("noise", {})
        _check_keys(noise, NOISE_KEYS, "sim.noise")
        for key in NOISE_KEYS:
            if key == "bias_tau_s":
                s.bias_tau_s = _num(noise, key, "sim.noise", 0.0, math.inf, lo_open=True)
            else:
                setattr(s, key, _num(noise, key, "sim.noise", 0.0))
        dist = sim.get("disturbance", {})
        _check_keys(dist, DISTURBANCE_KEYS, "sim.disturbance")
        s.sway_amplitude_deg = _triple(dist, "sway_amplitude_deg", "sim.disturbance", 0.0)
        s.sway_period_s = _triple(dist, "sway_period_s", "sim.disturbance", 0.0, lo_open=True)
        s.vibration_rms_mps = _num(dist, "vibration_rms_mps", "sim.disturbance", 0.0, 1.0)
        band = dist["vibration_band_hz"]
        if not isinstance(band, list | tuple) or len(band) != 2:
            raise ValueError(f"sim.disturbance.vibration_band_hz={band!r} needs [low, high] Hz")
        lo = _num({"low": band[0]}, "low", "sim.disturbance.vibration_band_hz", 0.0,
                  lo_open=True)
        hi = _num({"high": band[1]}, "high", "sim.disturbance.vibration_band_hz", lo,
                  s.rate_hz / 2.0)
        s.vibration_band_hz = (lo, hi)
        s.vibration_components = int(_num(dist, "vibration_components", "sim.disturbance",
                                          1, 64))
        arm = dist["lever_arm_m"]
        if not isinstance(arm, list | tuple) or len(arm) != 3:
            raise ValueError(f"sim.disturbance.lever_arm_m={arm!r} needs 3 values (x, y, z) m")
        s.lever_arm_m = np.array([_num({"lever_arm_m": v}, "lever_arm_m", "sim.disturbance",
                                       -10.0, 10.0) for v in arm])
        seed = sim.get("seed", 1)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"sim.seed={seed!r} must be an integer >= 0")
        s.seed = seed
        s.quadrature_nodes = int(_num(sim, "quadrature_nodes", "sim", 2, 8)
                                 if "quadrature_nodes" in sim else 4)
        rate = _num(table, "max_rate_deg_s", "table", 0.0, 3600.0, lo_open=True) \
            if "max_rate_deg_s" in table else 30.0
        acc = _num(table, "max_accel_deg_s2", "table", 0.0, 36000.0, lo_open=True) \
            if "max_accel_deg_s2" in table else 30.0
        s.table_limits = AxisLimits(rate, acc, None)
        for name in ("inner_travel_deg", "outer_travel_deg"):
            travel = table.get(name) or None
            if travel is not None:
                ok = isinstance(travel, list | tuple) and len(travel) == 2
                lo_t, hi_t = (float(travel[0]), float(travel[1])) if ok else (0.0, 0.0)
                if not (ok and math.isfinite(lo_t) and math.isfinite(hi_t) and lo_t < hi_t):
                    raise ValueError(f"table.{name}={travel!r} needs [lo, hi] deg with "
                                     "lo < hi, or [] for no stops")
                setattr(s, name, (lo_t, hi_t))
        return s
