"""``stim300`` codec: the STIM300 datagram 0x93 (rate, acceleration, inclination) in
incremental angle / incremental velocity mode, 38 bytes (wire-protocols.md).

Layout: id 0x93; gyro x/y/z int24 + status; accel x/y/z int24 + status; inclinometer
x/y/z int24 + status; counter u8; latency u16 (us); CRC-32/MPEG-2 over bytes 0-33 padded
with two zero bytes. All big-endian. Gyro LSB 2^-21 deg, accel LSB by range (10 g
default: 2^-22 m/s), inclinometer 2^-25 m/s. The datagram carries no temperature.
"""

from __future__ import annotations

import numpy as np

from drivers.imu import frame_scan
from drivers.imu.crc import crc32_mpeg2_rows
from drivers.imu.framing import FramedDecoder
from drivers.imu.quantize import CarryQuantizer

DATAGRAM_ID = 0x93
FRAME_LEN = 38
COUNTER_MODULUS = 256
GYRO_LSB_RAD = frame_scan.GYRO_LSB_STIM300  # 2^-21 deg
ACCEL_LSB_MPS = {2: 2.0**-24, 5: 2.0**-23, 10: 2.0**-22, 30: 2.0**-21, 80: 2.0**-19}
INCL_LSB_MPS = 2.0**-25
_INT24_MAX = 2**23 - 1


def _int24_bytes(counts: np.ndarray) -> np.ndarray:
    """(n, 3) int counts -> (n, 9) big-endian two's-complement bytes."""
    if np.any(np.abs(counts) > _INT24_MAX):
        raise ValueError("stim300: increment beyond the int24 field range")
    u = (counts.astype(np.int64) & 0xFFFFFF).astype(np.uint32)
    out = np.empty(counts.shape + (3,), dtype=np.uint8)
    out[..., 0] = u >> 16
    out[..., 1] = (u >> 8) & 0xFF
    out[..., 2] = u & 0xFF
    return out.reshape(len(counts), 9)


def _int24_values(raw: np.ndarray) -> np.ndarray:
    """(n, 9) bytes -> (n, 3) signed int64."""
    b = raw.reshape(len(raw), 3, 3).astype(np.int64)
    v = (b[..., 0] << 16) | (b[..., 1] << 8) | b[..., 2]
    return (v ^ 0x800000) - 0x800000


def pack(gyro_counts: np.ndarray, accel_counts: np.ndarray, counter_start: int = 0,
         incl_counts: np.ndarray | None = None, status: int = 0,
         latency_us: int = 0) -> bytes:
    """Datagrams from integer LSB counts (no rounding here)."""
    n = len(gyro_counts)
    frames = np.zeros((n, FRAME_LEN + 2), dtype=np.uint8)  # two pad bytes for the CRC
    frames[:, 0] = DATAGRAM_ID
    frames[:, 1:10] = _int24_bytes(np.asarray(gyro_counts))
    frames[:, 10] = status
    frames[:, 11:20] = _int24_bytes(np.asarray(accel_counts))
    frames[:, 20] = status
    incl = np.zeros((n, 3), np.int64) if incl_counts is None else np.asarray(incl_counts)
    frames[:, 21:30] = _int24_bytes(incl)
    frames[:, 30] = status
    frames[:, 31] = (counter_start + np.arange(n)) % COUNTER_MODULUS
    frames[:, 32] = (latency_us >> 8) & 0xFF
    frames[:, 33] = latency_us & 0xFF
    crc = crc32_mpeg2_rows(frames[:, :36])  # bytes 34-35 are still the zero padding
    frames[:, 34:38] = crc.astype(">u4").view(np.uint8).reshape(n, 4)
    return frames[:, :FRAME_LEN].tobytes()


class Encoder:
    """Increments -> datagrams, carrying the rounding remainder from sample to sample."""

    def __init__(self, accel_range_g: int = 10, counter_start: int = 0) -> None:
        if accel_range_g not in ACCEL_LSB_MPS:
            raise ValueError(f"stim300: accel range {accel_range_g} g, expected one of "
                             f"{sorted(ACCEL_LSB_MPS)}")
        self.accel_lsb_mps = ACCEL_LSB_MPS[accel_range_g]
        self.counter = counter_start
        self._gyro = CarryQuantizer(GYRO_LSB_RAD, 3)
        self._accel = CarryQuantizer(self.accel_lsb_mps, 3)

    def encode(self, dtheta_rad: np.ndarray, dv_mps: np.ndarray) -> bytes:
        g, a = self._gyro(dtheta_rad), self._accel(dv_mps)
        out = pack(g, a, self.counter)
        self.counter = (self.counter + len(g)) % COUNTER_MODULUS
        return out


def encode(dtheta_rad: np.ndarray, dv_mps: np.ndarray, counter_start: int = 0,
           accel_range_g: int = 10) -> bytes:
    """Datagrams for one run of samples (remainder carried within the run)."""
    return Encoder(accel_range_g, counter_start).encode(dtheta_rad, dv_mps)


class Decoder(FramedDecoder):
    """Stream decoder for stim300 0x93 datagrams: ``feed(bytes) -> ImuBatch``."""

    protocol = "stim300"
    header = bytes([DATAGRAM_ID])
    frame_len = FRAME_LEN
    counter_modulus = COUNTER_MODULUS
    kind = frame_scan.STIM300

    def __init__(self, rate_hz: float = 200.0, accel_range_g: int = 10) -> None:
        if accel_range_g not in ACCEL_LSB_MPS:
            raise ValueError(f"stim300: accel range {accel_range_g} g, expected one of "
                             f"{sorted(ACCEL_LSB_MPS)}")
        self.accel_lsb_mps = ACCEL_LSB_MPS[accel_range_g]
        super().__init__(rate_hz)

    def _accel_lsb(self) -> float:
        return self.accel_lsb_mps
