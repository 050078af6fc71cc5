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
from drivers.imu.rates import DISCRETE_HZ

HEADER = b"\xfe\x81\xff\x55"
FRAME_LEN = 36
COUNTER_MODULUS = 128
G_MPS2 = 9.80665
ALL_VALID = 0x77
RATES_HZ = DISCRETE_HZ["kvh1750"]


def encode(dtheta_rad: np.ndarray, dv_mps: np.ndarray, rate_hz: float, counter_start: int = 0,
           status: int | np.ndarray = ALL_VALID,
           temperature_c: int | np.ndarray = 25, *,
           accel_g: np.ndarray | None = None) -> bytes:
    """Frames for n samples of increments: (n, 3) rad and (n, 3) m/s at ``rate_hz``.
    Each value is rounded to float32 on its own (``Encoder`` carries the remainders);
    ``accel_g`` gives the float32 accelerations directly (then ``dv_mps`` is ignored)."""
    gyro = np.atleast_2d(np.asarray(dtheta_rad, dtype=np.float64)).astype(np.float32)
    if accel_g is None:
        dv = np.atleast_2d(np.asarray(dv_mps, dtype=np.float64))
        accel_g = dv * (rate_hz / G_MPS2)
    accel = np.atleast_2d(np.asarray(accel_g)).astype(np.float32)
    return _frames(gyro, accel, counter_start, status, temperature_c)


def _frames(gyro: np.ndarray, accel: np.ndarray, counter_start: int,
            status: int | np.ndarray, temperature_c: int | np.ndarray) -> bytes:
    """The frames of (n, 3) float32 gyro and accel values."""
    n = gyro.shape[0]
    status_byte = np.empty(n, np.int64)  # one signature of _pack, whatever was given
    status_byte[:] = np.asarray(status).astype(np.uint8)
    temp = np.empty(n, np.int64)
    temp[:] = np.rint(temperature_c).astype(np.int16)
    out = np.empty(n * FRAME_LEN, np.uint8)
    _pack(np.ascontiguousarray(gyro).view(np.uint32), np.ascontiguousarray(accel).view(np.uint32),
          counter_start % COUNTER_MODULUS, status_byte, temp, out, frame_scan.CRC_TABLE)
    return out.tobytes()


@njit(cache=True, nogil=True)
def _pack(gyro_bits: np.ndarray, accel_bits: np.ndarray, counter_start: int,
          status: np.ndarray, temp: np.ndarray, out: np.ndarray, table: np.ndarray) -> None:
    """Write n frames into ``out`` (n * 36 bytes): the float32 values as their IEEE
    bits (n, 3), big-endian, then status, counter, temperature and the CRC."""
    for k in range(gyro_bits.shape[0]):
        i = k * FRAME_LEN
        out[i], out[i + 1], out[i + 2], out[i + 3] = 0xFE, 0x81, 0xFF, 0x55
        for j in range(3):
            _put_u32(out, i + 4 + 4 * j, np.int64(gyro_bits[k, j]))
            _put_u32(out, i + 16 + 4 * j, np.int64(accel_bits[k, j]))
        t = temp[k]
        out[i + 28] = status[k]
        out[i + 29] = (counter_start + k) % COUNTER_MODULUS
        out[i + 30] = (t >> 8) & 0xFF
        out[i + 31] = t & 0xFF
        _put_u32(out, i + 32, frame_scan.crc32_mpeg2_at(out, i, 32, table))


@njit(cache=True, nogil=True, **frame_scan.HELPER)
def _put_u32(out: np.ndarray, i: int, v: int) -> None:
    out[i], out[i + 1] = (v >> 24) & 0xFF, (v >> 16) & 0xFF
    out[i + 2], out[i + 3] = (v >> 8) & 0xFF, v & 0xFF


def _float32_carry(values: np.ndarray, carry: np.ndarray) -> np.ndarray:
    """Round (n, 3) values to float32, carrying each remainder into the next sample. The
    array is made here, not in the compiled loop: numba's allocation would add to its
    compile on a first run."""
    out = np.empty(values.shape, np.float32)
    _carry_into(values, carry, out)
    return out


@njit(cache=True, nogil=True)
def _carry_into(values: np.ndarray, carry: np.ndarray, out: np.ndarray) -> None:
    """The loop of ``_float32_carry``, into ``out``."""
    for k in range(values.shape[0]):
        for j in range(values.shape[1]):
            want = values[k, j] + carry[j]
            out[k, j] = np.float32(want)
            carry[j] = want - np.float64(out[k, j])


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
        out = _frames(g, a, self.counter, ALL_VALID, 25)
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
