"""``kvh1750`` codec: the KVH 1750 36-byte binary frame (wire-protocols.md).

Big-endian: header FE 81 FF 55, gyro x/y/z float32 delta-angle (rad), accel x/y/z float32
mean specific force over the interval (g), status u8, counter u8 (0..127), temperature
int16 (deg C), CRC-32/MPEG-2 over bytes 0-31. The driver converts the mean specific
force to a velocity increment, ``dv = f * 9.80665 / rate``; the float32 value survives
the round trip exactly.
"""

from __future__ import annotations

import numpy as np

from drivers.imu.crc import crc32_mpeg2_rows
from drivers.imu.framing import FramedDecoder

HEADER = b"\xfe\x81\xff\x55"
FRAME_LEN = 36
COUNTER_MODULUS = 128
G_MPS2 = 9.80665
ALL_VALID = 0x77
RATES_HZ = (100, 200, 250, 500, 1000)

_BODY = np.dtype([("header", ">u4"), ("gyro", ">f4", 3), ("accel", ">f4", 3),
                  ("status", "u1"), ("counter", "u1"), ("temp", ">i2"), ("crc", ">u4")])
assert _BODY.itemsize == FRAME_LEN


def encode(dtheta_rad: np.ndarray, dv_mps: np.ndarray, rate_hz: float, counter_start: int = 0,
           status: int | np.ndarray = ALL_VALID,
           temperature_c: int | np.ndarray = 25) -> bytes:
    """Frames for n samples of increments: (n, 3) rad and (n, 3) m/s at ``rate_hz``."""
    dtheta = np.atleast_2d(np.asarray(dtheta_rad, dtype=np.float64))
    dv = np.atleast_2d(np.asarray(dv_mps, dtype=np.float64))
    n = dtheta.shape[0]
    rec = np.zeros(n, dtype=_BODY)
    rec["header"] = int.from_bytes(HEADER, "big")
    rec["gyro"] = dtheta.astype(np.float32)
    rec["accel"] = (dv * (rate_hz / G_MPS2)).astype(np.float32)
    rec["status"] = status
    rec["counter"] = (counter_start + np.arange(n)) % COUNTER_MODULUS
    rec["temp"] = np.rint(temperature_c)
    raw = rec.view(np.uint8).reshape(n, FRAME_LEN)
    rec["crc"] = crc32_mpeg2_rows(raw[:, :32])
    return rec.tobytes()


class Decoder(FramedDecoder):
    """Stream decoder for kvh1750 frames: ``feed(bytes) -> ImuBatch``."""

    protocol = "kvh1750"
    header = HEADER
    frame_len = FRAME_LEN
    counter_modulus = COUNTER_MODULUS

    def _crc_ok(self, frames: np.ndarray) -> np.ndarray:
        got = frames[:, 32:36].copy().view(">u4")[:, 0]
        return crc32_mpeg2_rows(frames[:, :32]) == got

    def _parse(self, frames: np.ndarray) -> dict[str, np.ndarray]:
        rec = np.ascontiguousarray(frames).view(_BODY)[:, 0]
        return {
            "dtheta_rad": rec["gyro"].astype(np.float64),
            "dv_mps": rec["accel"].astype(np.float64) * (G_MPS2 / self.rate_hz),
            "status": rec["status"].copy(),
            "counter": rec["counter"].astype(np.int64),
            "temperature_c": rec["temp"].astype(np.float64),
        }
