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
                     "accel_bias_rw_ug_rt_s": 0.4, "bias_tau_s": 300.0,
                     "base_velocity_sigma_mps": 0.0, "base_velocity_tau_s": 1.5,
                     "base_velocity_period_s": 0.0}


def noise_defaults(noise: Noise) -> dict[str, float]:
    """Filter noise from the sensor's data sheet (``[sim.noise]`` on simulated hardware),
    with floors that keep the filter from becoming over-confident on noise-free data.

    The bias instability is first-order Gauss-Markov (sigma, tau): the filter carries it
    as such, driven by the white noise 2 sigma^2 / tau of the random-walk keys; a random
    walk of that strength would over-state its wander over the calibration's minutes.
    """
    tau = noise.bias_tau_s
    return {"bias_tau_s": tau,
            "gyro_arw_deg_rt_h": max(noise.gyro_arw_deg_rt_h, 1e-5),
            "accel_vrw_ug_rt_hz": max(noise.accel_white_ug_rt_hz, 0.5),
            "gyro_drift_rw_deg_h_rt_s": max(noise.gyro_bias_instability_deg_h
                                            * math.sqrt(2.0 / tau), 1e-6),
            "accel_bias_rw_ug_rt_s": max(noise.accel_bias_instability_ug
                                         * math.sqrt(2.0 / tau), 1e-3)}


def base_defaults(dist: Disturbance) -> dict[str, float]:
    """Base-motion noise from the site survey (``[sim.disturbance]`` in simulation).

    The sway is a sum of oscillations, so its velocity gets damped second-order
    oscillator states (velocity and displacement per axis) of its rms: its centre period
    is the rms-weighted one, its envelope correlation time the inverse of the rms-weighted
    spread of the sway frequencies (the oscillator's half-power band then spans them),
    at most 20 centre periods over 2 pi (a sway is never a pure line). Unlike a
    first-order velocity model, it has no power at zero frequency, as a base that sways
    about a fixed point has none: it does not invent slow base motion. These are the
    isotropic values; ``sway_lines`` gives the chain what it needs to split them per
    axis. The vibration (2-20 Hz) stays in the white measurement noise, its 3-D rms
    shared by the three axes. On a still base the velocity is
    exactly zero and the measurement noise is only a floor that keeps the update well
    conditioned: 0.1 mm/s (at 0.5 mm/s the Monte Carlo errors of the terms seen through
    slow tilts were a fifth below their 1-sigma).
    """
    lever = float(np.linalg.norm(np.asarray(dist.lever_arm_m, float)))
    sway = w_mean = w_sq = 0.0
    for a, t in zip(dist.sway_amplitude_deg.values(), dist.sway_period_s.values()):
        w = 2.0 * math.pi / t
        var = (math.radians(a) * w * lever) ** 2 / 2.0
        sway += var
        w_mean += var * w
        w_sq += var * w * w
    out = {"base_velocity_sigma_mps": math.sqrt(sway), "base_velocity_tau_s": 1.5,
           "base_velocity_period_s": 0.0,
           "zero_velocity_sigma_mps": max(dist.vibration_rms_mps / math.sqrt(3.0), 1e-4)}
    if sway > 0:
        w0 = w_mean / sway
        spread = math.sqrt(max(w_sq / sway - w0 * w0, 0.0))
        out["base_velocity_period_s"] = 2.0 * math.pi / w0
        out["base_velocity_tau_s"] = 1.0 / max(spread, 0.05 * w0)
    return out


def sway_lines(cfg: Any, name: str) -> np.ndarray | None:
    """The surveyed sway as lines of IMU velocity, rows (v_x, v_y, v_z, omega): the
    velocity amplitude in b (m/s) of each sway component (roll about b's x, pitch about
    its z, yaw about its y, at the lever arm), and its angular frequency (rad/s).

    None unless the base velocity noise is "auto" and the site sways: the chain then
    gives each n axis its own oscillator (``FilterModel.set_base_attitude``).
    """
    s = of(cfg)
    dist = s.sim.disturbance
    own = s.procedure_settings(name)
    assert isinstance(own, AlignmentFilter), name
    if dist is None or own.base_velocity_sigma_mps != AUTO:
        return None
    lever = np.asarray(dist.lever_arm_m, float)
    axes = {"roll": (1.0, 0.0, 0.0), "pitch": (0.0, 0.0, 1.0), "yaw": (0.0, 1.0, 0.0)}
    rows = []
    for k, a in dist.sway_amplitude_deg.model_dump().items():
        w = 2.0 * math.pi / getattr(dist.sway_period_s, k)
        v = math.radians(a) * w * np.cross(np.asarray(axes[k]), lever)
        if np.any(v != 0.0):
            rows.append([*v, w])
    return np.array(rows) if rows else None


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
