"""Run a procedure path on the simulated world (direct, no wire) and collect its samples.

Shared by the chain tests and benchmarks/: the world executes the path's moves at the
sample boundary at or after each step's time, exactly as the runner would.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.imu.base import ImuBatch
from drivers.sim.scenario import SimSettings, load_scenario
from drivers.sim.world import World
from procedures.path import Path


def resolved_cfg(scenario: str = "paper", **over: dict) -> dict:
    """A resolved config: the scenario file merged with the given sections."""
    cfg = load_scenario(scenario)
    cfg.setdefault("sim", {})["scenario"] = scenario
    for section, values in over.items():
        target = cfg.setdefault(section, {})
        for k, v in values.items():
            if isinstance(v, dict) and isinstance(target.get(k), dict):
                target[k] = {**target[k], **v}
            else:
                target[k] = v
    return cfg


def run_path(cfg: dict, path: Path) -> tuple[ImuBatch, World, np.ndarray]:
    """Drive the path on a World built from cfg: all samples of its duration, the world,
    and the true C_r^n at each sample end (n, 3, 3)."""
    world = World(SimSettings.from_config(cfg))
    rate = world.rate_hz
    n_total = int(round(path.duration_s * rate))
    parts = []
    for axis in (1, 2):
        world.enable(axis)
    for step in path.steps:
        k = min(int(math.ceil(step.at_s * rate - 1e-9)), n_total)
        if k > world.sample_index:
            parts.append(world.step(k - world.sample_index))
        world.set_limits(int(step.axis), step.max_rate_deg_s, step.max_accel_deg_s2)
        if step.command == "move_by":
            world.move_by(int(step.axis), step.value_deg)
        else:
            world.move_to(int(step.axis), step.value_deg)
    if n_total > world.sample_index:
        parts.append(world.step(n_total - world.sample_index))
    index = np.concatenate([p.index for p in parts])
    th = np.concatenate([p.dtheta_rad for p in parts])
    dv = np.concatenate([p.dv_mps for p in parts])
    n = index.size
    batch = ImuBatch(index, th, dv, np.full(n, 0x77, np.uint8), index.copy(), np.zeros(n), rate)
    return batch, world, np.concatenate([p.c_rn for p in parts])
