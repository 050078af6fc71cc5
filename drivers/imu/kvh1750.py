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



def encode(dtheta_rad: np.ndarray, dv_mps: np.ndarray, rate_hz: float, counter_start: int = 0,
           status: int | np.ndarray = ALL_VALID,
           temperature_c: int | np.ndarray = 25, *,
           accel_g: np.ndarray | None = None) -> bytes:
    """Frames for n samples of increments: (n, 3) rad and (n, 3) m/s at ``rate_hz``.
    Each value is rounded to float32 on its own (``Encoder`` carries the remainders);
    ``accel_g`` gives the float32 accelerations directly (then ``dv_mps`` is ignored)."""
    dtheta = _rows(dtheta_rad)
    n = dtheta.shape[0]
    accel = _rows(accel_g) if accel_g is not None else _rows(dv_mps) * (rate_hz / G_MPS2)
    status_n = np.ascontiguousarray(np.broadcast_to(np.asarray(status, np.int64), (n,)))
    temp_n = np.ascontiguousarray(np.broadcast_to(
        np.rint(np.asarray(temperature_c, np.float64)).astype(np.int64), (n,)))
    return _frames(dtheta, accel, np.zeros(3), np.zeros(3), False, int(counter_start),
                   status_n, temp_n, frame_scan.CRC_TABLE).tobytes()


def _rows(values: np.ndarray | list) -> np.ndarray:
    """(n, 3) C-ordered float64: one compiled signature whatever the caller passed."""
    return np.ascontiguousarray(np.atleast_2d(np.asarray(values, dtype=np.float64)))


@njit(cache=True, nogil=True)
def _frames(gyro_rad, accel_g, gyro_carry, accel_carry, carry, counter_start, status,
            temp_c, table):
    """(n, 36) uint8 frames: the values rounded to float32 (with ``carry``, each
    remainder carried into the next sample in the two carry arrays), big-endian, the
    counter from ``counter_start``, the CRC over bytes 0-31."""
    n = gyro_rad.shape[0]
    out = np.zeros(n * FRAME_LEN, np.uint8)
    value = np.empty(6, np.float32)
    bits = value.view(np.uint32)
    for k in range(n):
        base = k * FRAME_LEN
        for j in range(3):
            want = gyro_rad[k, j] + gyro_carry[j] if carry else gyro_rad[k, j]
            value[j] = np.float32(want)
            if carry:
                gyro_carry[j] = want - np.float64(value[j])
            want = accel_g[k, j] + accel_carry[j] if carry else accel_g[k, j]
            value[3 + j] = np.float32(want)
            if carry:
                accel_carry[j] = want - np.float64(value[3 + j])
        out[base] = 0xFE
        out[base + 1] = 0x81
        out[base + 2] = 0xFF
        out[base + 3] = 0x55
        for m in range(6):
            u = bits[m]
            at = base + 4 + 4 * m
            out[at] = (u >> 24) & 0xFF
            out[at + 1] = (u >> 16) & 0xFF
            out[at + 2] = (u >> 8) & 0xFF
            out[at + 3] = u & 0xFF
        out[base + 28] = status[k] & 0xFF
        out[base + 29] = (counter_start + k) % COUNTER_MODULUS
        t = temp_c[k] & 0xFFFF
        out[base + 30] = (t >> 8) & 0xFF
        out[base + 31] = t & 0xFF
        crc = frame_scan.crc32_mpeg2_at(out, base, 32, table)
        out[base + 32] = (crc >> 24) & 0xFF
        out[base + 33] = (crc >> 16) & 0xFF
        out[base + 34] = (crc >> 8) & 0xFF
        out[base + 35] = crc & 0xFF
    return out.reshape(n, FRAME_LEN)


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
        dtheta = _rows(dtheta_rad)
        accel_g = _rows(dv_mps) * (self.rate_hz / G_MPS2)
        n = dtheta.shape[0]
        out = _frames(dtheta, accel_g, self._gyro_carry, self._accel_carry, True,
                      int(self.counter), np.full(n, ALL_VALID, np.int64),
                      np.full(n, 25, np.int64), frame_scan.CRC_TABLE)
        self.counter = (self.counter + n) % COUNTER_MODULUS
        return out.tobytes()


class Decoder(FramedDecoder):
    """Stream decoder for kvh1750 frames: ``feed(bytes) -> ImuBatch``."""

    protocol = "kvh1750"
    header = HEADER
    frame_len = FRAME_LEN
    counter_modulus = COUNTER_MODULUS
    kind = frame_scan.KVH1750

    def _accel_lsb(self) -> float:
        return G_MPS2 / self.rate_hz
