"""The compiled loops that every wire run loads, loaded (on a cold numba cache:
compiled) at once: by the suite's warm-up (tests/conftest.py) and by each forking
server (tests/_forked.py)."""

from __future__ import annotations

import numpy as np


def load_device_kernels() -> None:
    """Every IMU protocol's decoder and emulator encoder, and the strapdown both ways."""
    from bench.nav.strapdown import NavState, navigate
    from drivers.imu import PROTOCOLS, load_decoder
    from drivers.sim.kernels import load_encoder

    for protocol in PROTOCOLS:
        load_decoder(protocol)
        load_encoder(protocol)
    dtheta, dv = np.full((10, 3), 1e-6), np.full((10, 3), 1e-3)
    state = NavState(np.eye(3), np.zeros(3), 0.6, 2.0, 10.0)
    navigate(state, dtheta, dv, 200.0)
    navigate(state, dtheta, dv, 200.0, reverse=True)


def load_world_kernel() -> None:
    """The simulated world's step."""
    from drivers.sim.scenario import SimSettings, load_scenario
    from drivers.sim.world import World

    World(SimSettings.from_config(load_scenario("paper"))).step(10)
