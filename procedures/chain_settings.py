"""The alignment chain's settings: the validated ``[procedure.<name>]`` with "auto" filled.

The keys and their ranges are the schema's (``bench.settings.procedures.AlignmentFilter``).
What is left here is physics, not checking: the "auto" (-1) noise settings derived from
what the bench knows of the sensor and the base.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bench.settings import of
from bench.settings.procedures import AUTO, AUTO_KEYS, AlignmentFilter
from bench.settings.sections import Disturbance, Noise

# "auto" values with no [sim.noise] / [sim.disturbance] to derive them from: a
# navigation-grade FOG IMU on a lab bench (conventions.md "realistic")
HARDWARE_DEFAULTS = {"zero_velocity_sigma_mps": 0.002, "gyro_arw_deg_rt_h": 0.0005,
                     "accel_vrw_ug_rt_hz": 10.0, "gyro_drift_rw_deg_h_rt_s": 2.5e-4,
                     "accel_bias_rw_ug_rt_s": 0.4, "base_velocity_sigma_mps": 0.0,
                     "base_velocity_tau_s": 1.5}


def noise_defaults(noise: Noise) -> dict[str, float]:
    """Filter noise from the sensor's data sheet (``[sim.noise]`` on simulated hardware),
    with floors that keep the filter from becoming over-confident on noise-free data."""
    tau = noise.bias_tau_s
    return {"gyro_arw_deg_rt_h": max(noise.gyro_arw_deg_rt_h, 1e-5),
            "accel_vrw_ug_rt_hz": max(noise.accel_white_ug_rt_hz, 0.5),
            "gyro_drift_rw_deg_h_rt_s": max(noise.gyro_bias_instability_deg_h
                                            * math.sqrt(2.0 / tau), 1e-6),
            "accel_bias_rw_ug_rt_s": max(noise.accel_bias_instability_ug
                                         * math.sqrt(2.0 / tau), 1e-3)}


def base_defaults(dist: Disturbance) -> dict[str, float]:
    """Base-motion noise from the site survey (``[sim.disturbance]`` in simulation).

    The sway velocity gets first-order Gauss-Markov states of its rms. A Gauss-Markov
    process has low-frequency power 2 sigma^2 tau that a sinusoid lacks, so a long tau
    invents slow base motion the filter must allow for: tau = P / (2 pi) (P the
    rms-weighted sway period) makes the calibration over-cautious. Shortening tau, the
    Monte Carlo 1-sigma stops changing below about P / (24 pi) (0.1 s for the
    ``disturbed`` sway; the sway then decorrelates between the 10 Hz updates, which a
    sinusoid's zero low-frequency power allows); that value is used, five filter steps
    or more at 200 Hz. The vibration (2-20 Hz) stays in the white measurement noise.
    On a still base the velocity is exactly zero and the measurement noise is only a
    floor that keeps the update well conditioned: 0.1 mm/s (at 0.5 mm/s the Monte Carlo
    errors of the terms seen through slow tilts were a fifth below their 1-sigma).
    """
    lever = float(np.linalg.norm(np.asarray(dist.lever_arm_m, float)))
    sway = period_weighted = 0.0
    for a, t in zip(dist.sway_amplitude_deg.values(), dist.sway_period_s.values()):
        var = (math.radians(a) * 2.0 * math.pi / t * lever) ** 2 / 2.0
        sway += var
        period_weighted += var * t
    return {"base_velocity_sigma_mps": math.sqrt(sway),
            "base_velocity_tau_s": (period_weighted / sway / (24.0 * math.pi)
                                    if sway > 0 else 1.5),
            "zero_velocity_sigma_mps": max(dist.vibration_rms_mps, 1e-4)}


def chain_settings(cfg: Any, name: str) -> AlignmentFilter:
    """``[procedure.<name>]`` of the run, each "auto" (-1) key replaced by its value."""
    s = of(cfg)
    own = s.procedure_settings(name)
    assert isinstance(own, AlignmentFilter), name
    auto = dict(HARDWARE_DEFAULTS)
    if s.sim.noise is not None:
        auto.update(noise_defaults(s.sim.noise))
    if s.sim.disturbance is not None:
        auto.update(base_defaults(s.sim.disturbance))
    filled = {k: auto[k] for k in AUTO_KEYS if getattr(own, k) == AUTO}
    return own.model_copy(update=filled)
