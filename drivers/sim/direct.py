"""The direct (no wire) backend: the ``Imu`` and ``Turntable`` interfaces over a World.

For fast unit tests and ``sim.transport = "direct"``. The wire emulators share the same
World model, so what a procedure sees differs only by the codec's quantisation.
"""

from __future__ import annotations

import numpy as np

from drivers.imu.base import Imu, ImuBatch, ImuHealth
from drivers.sim.world import World
from drivers.table.base import Axis, AxisLimits, AxisStatus, Turntable


class DirectImu(Imu):
    """Each ``read`` steps the world by ``batch_samples`` slots and returns them."""

    protocol = "direct"
    batch_samples: int  # always set: the runner sizes each read to its next event

    def __init__(self, world: World, batch_samples: int = 200,
                 max_samples: int | None = None) -> None:
        if int(batch_samples) <= 0:
            raise ValueError(f"batch_samples={batch_samples!r} must be > 0")
        self.world = world
        self.batch_samples = int(batch_samples)
        self.max_samples = max_samples  # None: endless; else EOFError after that many
        self._health = ImuHealth()
        self._open = False
        self._emitted = 0

    @property
    def rate_hz(self) -> float:
        return self.world.rate_hz

    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        self._open = False

    def configure(self, rate_hz: float | None = None) -> float:
        """The world's rate is fixed by its settings; a different demand is refused."""
        if rate_hz is not None and float(rate_hz) != self.world.rate_hz:
            raise ValueError(f"rate_hz={rate_hz!r}: the simulated IMU runs at "
                             f"{self.world.rate_hz:g} Hz (set imu.rate_hz)")
        return self.world.rate_hz

    def read(self, timeout_s: float = 0.5) -> ImuBatch:
        n = self.batch_samples
        if self.max_samples is not None:
            n = min(n, self.max_samples - self._emitted)
            if n <= 0:
                raise EOFError("direct IMU: the configured number of samples is done")
        s = self.world.step(n)
        self._emitted += n
        self._health.frames += n
        return ImuBatch(s.index, s.dtheta_rad, s.dv_mps, np.full(n, 0x77, np.uint8),
                        s.index % 128, np.full(n, 25.0), s.rate_hz)

    @property
    def health(self) -> ImuHealth:
        return self._health


class DirectTable(Turntable):
    """Turntable calls go straight to the world's axes, at the world's current time."""

    protocol = "direct"

    def __init__(self, world: World, limits: dict[Axis, AxisLimits] | None = None) -> None:
        self.world = world
        if limits:
            for axis, lim in limits.items():
                world.set_limits(axis, lim.max_rate_deg_s, lim.max_accel_deg_s2)

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def enable(self, axis: Axis) -> None:
        self.world.enable(axis)

    def limits(self, axis: Axis) -> AxisLimits:
        return self.world.limits(axis)

    def set_limits(self, axis: Axis, max_rate_deg_s: float, max_accel_deg_s2: float) -> None:
        self.world.set_limits(axis, max_rate_deg_s, max_accel_deg_s2)

    def move_to(self, axis: Axis, position_deg: float) -> None:
        if self.world.axes[Axis(int(axis))].mode != "Position":
            self.world.set_mode(axis, "Position")
        self.world.move_to(axis, position_deg)

    def move_by(self, axis: Axis, delta_deg: float) -> None:
        if self.world.axes[Axis(int(axis))].mode != "Position":
            self.world.set_mode(axis, "Position")
        self.world.move_by(axis, delta_deg)

    def set_rate(self, axis: Axis, rate_deg_s: float) -> None:
        self.world.set_rate(axis, rate_deg_s, select_mode=True)

    def stop(self, axis: Axis) -> None:
        self.world.stop(axis)

    def estop(self) -> None:
        self.world.estop()

    def status(self, axis: Axis) -> AxisStatus:
        return self.world.axis_status(axis)
