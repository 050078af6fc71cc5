"""IMU drivers: ``open_imu(protocol, port, ...)`` picks the transport by protocol."""

from __future__ import annotations

from drivers.errors import UsageError
from drivers.imu.base import Imu, ImuBatch, ImuHealth
from drivers.replies import SimLink

PROTOCOLS = ("kvh1750", "stim300", "can-imu")

__all__ = ["PROTOCOLS", "Imu", "ImuBatch", "ImuHealth", "load_decoder", "open_imu"]


def open_imu(protocol: str, port: str | None, *, baudrate: int = 921600,
             rate_hz: float | None = None, raw_sink=None,
             sim_link: SimLink | None = None) -> Imu:
    """An (unopened) IMU driver: serial protocols on a pyserial URL, can-imu on a
    ``can://<interface>/<channel>`` URL. Bad names give one-line UsageErrors.
    ``sim_link``: a simulated IMU's sync line (command replies wait on the device,
    drivers/replies.py); None on real hardware."""
    if protocol not in PROTOCOLS:
        raise UsageError(f"IMU protocol '{protocol}': expected one of {', '.join(PROTOCOLS)}")
    if not port:
        raise UsageError(f"IMU port for {protocol}: expected a port URL "
                         "(/dev/ttyUSB0, socket://host:port, can://virtual/bench)")
    if protocol == "can-imu":
        from drivers.imu.can_imu_driver import CanImu

        return CanImu(port, rate_hz=rate_hz, raw_sink=raw_sink)
    if port.startswith("can://"):
        raise UsageError(f"IMU port '{port}': {protocol} is a serial protocol; expected a "
                         "serial port or pyserial URL, not can://")
    from drivers.imu.serial_imu import SerialImu

    return SerialImu(port, protocol, baudrate=baudrate, rate_hz=rate_hz, raw_sink=raw_sink,
                     sim_link=sim_link)


def load_decoder(protocol: str) -> None:
    """Load (on a cold numba cache: compile) the protocol decoder's compiled kernels now,
    so that a run's first bytes never wait on a compile (an empty input takes the same
    kernel signatures as a stream)."""
    import numpy as np

    if protocol == "can-imu":
        from drivers.imu.can_imu_codec import Decoder as CanDecoder

        CanDecoder().feed_frames(np.zeros(0, np.int64), np.zeros(0, bool),
                                 np.zeros((0, 8), np.uint8))
    elif protocol in PROTOCOLS:
        from drivers.imu import kvh1750, stim300

        (kvh1750.Decoder if protocol == "kvh1750" else stim300.Decoder)().feed(b"")
