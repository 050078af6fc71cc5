"""The simulated world's settings, in the units the simulator computes with.

The keys, their ranges and the scenarios (``bench/settings/scenarios/*.toml``) are the
settings schema's (:mod:`bench.settings`, docs/config.md); ``SimSettings.from_config``
takes the validated settings of a run and only converts them (arrays, tuples, axis
limits). It checks nothing: a plain dict is resolved, and validated, by
``bench.settings.of`` (over the scenario it names).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bench.nav.imu_errors import ImuErrors
from bench.settings import Config, Settings, load_scenario, of
from bench.settings.sections import Disturbance, Noise
from drivers.table.base import AxisLimits

__all__ = ["SimSettings", "load_scenario"]


@dataclass
class SimSettings:
    """Everything the simulated world needs, in the units of the names."""

    scenario: str
    rate_hz: float
    latitude_deg: float
    longitude_deg: float
    height_m: float
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    errors: ImuErrors
    seed: int
    quadrature_nodes: int
    table_limits: AxisLimits  # hardware maxima
    gyro_arw_deg_rt_h: float
    accel_white_ug_rt_hz: float
    gyro_bias_instability_deg_h: float
    accel_bias_instability_ug: float
    bias_tau_s: float
    gyro_quantum_rad: float
    accel_quantum_mps: float
    sway_amplitude_deg: np.ndarray  # roll, pitch, yaw
    sway_period_s: np.ndarray
    vibration_rms_mps: float
    vibration_band_hz: tuple[float, float]
    vibration_components: int
    lever_arm_m: np.ndarray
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
    def from_config(cls, cfg: Config | Settings | dict | None = None) -> SimSettings:
        """From a run's settings (a plain dict: a layer over its scenario's defaults)."""
        s = of(cfg, sim=True)
        sim, att = s.sim, s.sim.attitude
        noise = sim.noise if sim.noise is not None else Noise()  # absent: none
        d = sim.disturbance if sim.disturbance is not None else Disturbance()
        return cls(scenario=sim.scenario, rate_hz=float(s.imu.rate_hz),
                   latitude_deg=s.site.latitude_deg, longitude_deg=s.site.longitude_deg,
                   height_m=s.site.height_m, heading_deg=att.heading_deg,
                   pitch_deg=att.pitch_deg, roll_deg=att.roll_deg,
                   errors=ImuErrors.from_config(sim.imu_errors.model_dump()), seed=sim.seed,
                   quadrature_nodes=sim.quadrature_nodes,
                   table_limits=AxisLimits(s.table.max_rate_deg_s, s.table.max_accel_deg_s2,
                                           None),
                   gyro_arw_deg_rt_h=noise.gyro_arw_deg_rt_h,
                   accel_white_ug_rt_hz=noise.accel_white_ug_rt_hz,
                   gyro_bias_instability_deg_h=noise.gyro_bias_instability_deg_h,
                   accel_bias_instability_ug=noise.accel_bias_instability_ug,
                   bias_tau_s=noise.bias_tau_s, gyro_quantum_rad=noise.gyro_quantum_rad,
                   accel_quantum_mps=noise.accel_quantum_mps,
                   sway_amplitude_deg=np.array(d.sway_amplitude_deg.values()),
                   sway_period_s=np.array(d.sway_period_s.values()),
                   vibration_rms_mps=d.vibration_rms_mps,
                   vibration_band_hz=(d.vibration_band_hz[0], d.vibration_band_hz[1]),
                   vibration_components=d.vibration_components,
                   lever_arm_m=np.array(d.lever_arm_m),
                   inner_travel_deg=s.table.travel("inner"),
                   outer_travel_deg=s.table.travel("outer"))
