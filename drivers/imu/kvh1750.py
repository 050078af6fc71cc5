"""``kvh1750`` codec: the KVH 1750 36-byte binary frame (wire-protocols.md).

Big-endian: header FE 81 FF 55, gyro x/y/z float32 delta-angle (rad), accel x/y/z float32
mean specific force over the interval (g), status u8, counter u8 (0..127), temperature
int16 (deg C), CRC-32/MPEG-2 over bytes 0-31. The driver converts the mean specific
force to a velocity increment, ``dv = f * 9.80665 / rate``; the float32 value survives
the round trip exactly.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from drivers.imu import frame_scan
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
           temperature_c: int | np.ndarray = 25, *,
           accel_g: np.ndarray | None = None) -> bytes:
    """Frames for n samples of increments: (n, 3) rad and (n, 3) m/s at ``rate_hz``.
    Each value is rounded to float32 on its own (``Encoder`` carries the remainders);
    ``accel_g`` gives the float32 accelerations directly (then ``dv_mps`` is ignored)."""
    dtheta = np.atleast_2d(np.asarray(dtheta_rad, dtype=np.float64))
    dv = np.atleast_2d(np.asarray(dv_mps, dtype=np.float64))
    n = dtheta.shape[0]
    rec = np.zeros(n, dtype=_BODY)
    rec["header"] = int.from_bytes(HEADER, "big")
    rec["gyro"] = dtheta.astype(np.float32)
    rec["accel"] = accel_g if accel_g is not None else (dv * (rate_hz / G_MPS2)).astype(
        np.float32)
    rec["status"] = status
    rec["counter"] = (counter_start + np.arange(n)) % COUNTER_MODULUS
    rec["temp"] = np.rint(temperature_c)
    raw = rec.view(np.uint8).reshape(n, FRAME_LEN)
    rec["crc"] = _crc_rows(raw.reshape(-1), n, frame_scan.CRC_TABLE)
    return rec.tobytes()


@njit(cache=True, nogil=True)
def _crc_rows(flat: np.ndarray, n: int, table: np.ndarray) -> np.ndarray:
    """CRC-32/MPEG-2 over bytes 0-31 of each of the n frames in ``flat``."""
    out = np.empty(n, np.uint32)
    for k in range(n):
        out[k] = frame_scan.crc32_mpeg2_at(flat, k * FRAME_LEN, 32, table)
    return out


@njit(cache=True, nogil=True)
def _float32_carry(values: np.ndarray, carry: np.ndarray) -> np.ndarray:
    """Round (n, 3) values to float32, carrying each remainder into the next sample."""
    out = np.empty(values.shape, np.float32)
    for k in range(values.shape[0]):
        for j in range(values.shape[1]):
            want = values[k, j] + carry[j]
            out[k, j] = np.float32(want)
            carry[j] = want - np.float64(out[k, j])
    return out


class Encoder:
    """Increments -> frames, as an integrating IMU outputs them: each float32 rounding
    remainder is carried into the next sample, so the sum of the outputs is the true
    angle and velocity change and quantisation never accumulates into drift."""

    def __init__(self, rate_hz: float, counter_start: int = 0) -> None:
        self.rate_hz = float(rate_hz)
        self.counter = counter_start
        self._gyro_carry = np.zeros(3)
        self._accel_carry = np.zeros(3)

    def encode(self, dtheta_rad: np.ndarray, dv_mps: np.ndarray) -> bytes:
        dtheta = np.atleast_2d(np.asarray(dtheta_rad, dtype=np.float64))
        accel_g = np.atleast_2d(np.asarray(dv_mps, dtype=np.float64)) * (self.rate_hz / G_MPS2)
        g = _float32_carry(dtheta, self._gyro_carry)
        a = _float32_carry(accel_g, self._accel_carry)
        out = encode(g.astype(np.float64), a.astype(np.float64) * (G_MPS2 / self.rate_hz),
                     self.rate_hz, counter_start=self.counter, accel_g=a)
        self.counter = (self.counter + len(g)) % COUNTER_MODULUS
        return out


class Decoder(FramedDecoder):
    """Stream decoder for kvh1750 frames: ``feed(bytes) -> ImuBatch``."""

    protocol = "kvh1750"
    header = HEADER
    frame_len = FRAME_LEN
    counter_modulus = COUNTER_MODULUS
    kind = frame_scan.KVH1750

    def _accel_lsb(self) -> float:
        return G_MPS2 / self.rate_hz
