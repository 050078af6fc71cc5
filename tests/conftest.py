"""Session set-up: load (or, on a clean clone, compile and cache) the numba kernels once
in the test process, so the wire-level subprocess tests start from a warm cache."""

from __future__ import annotations

import numpy as np


def pytest_sessionstart(session) -> None:
    from bench.nav.strapdown import NavState, navigate
    from drivers.imu import kvh1750
    from drivers.sim.scenario import SimSettings, load_scenario
    from drivers.sim.world import World

    world = World(SimSettings.from_config(load_scenario("paper")))
    samples = world.step(10)
    kvh1750.Encoder(world.rate_hz).encode(samples.dtheta_rad, samples.dv_mps)
    state = NavState(samples.c_rn[0], np.zeros(3), samples.lat_rad[0], samples.lon_rad[0],
                     samples.height_m[0])
    navigate(state, samples.dtheta_rad, samples.dv_mps, world.rate_hz)
    navigate(state, samples.dtheta_rad, samples.dv_mps, world.rate_hz, reverse=True)
