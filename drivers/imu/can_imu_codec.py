"""``can-imu`` codec: our three-frame CAN layout, defined in ``can_imu_frames.dbc`` and
encoded and decoded with cantools (wire-protocols.md; details in docs/protocols.md).

One sample is three classic 8-byte frames at ``base_id + 0/1/2`` (x, y, z axis). Each
frame carries the axis's delta-angle (int24, 1e-8 rad), delta-velocity (int24, 1e-6 m/s),
two valid bits, a 4-bit rolling counter shared by the three frames, and a CRC-8/SAE-J1850
over the identifier and data bytes 0-6. The encoder carries each rounding remainder into
the next sample. The decoder yields a sample only when all three frames with one counter
arrived with good CRCs; a broken set is one lost sample (found from the counter).
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

import can
import cantools
import numpy as np

from drivers.imu.base import ImuBatch, ImuHealth
from drivers.imu.crc import crc8_sae_j1850
from drivers.imu.quantize import CarryQuantizer

DBC_PATH = Path(__file__).with_name("can_imu_frames.dbc")
DEFAULT_BASE_ID = 0x100
COUNTER_MODULUS = 16
_DB = cast(cantools.database.can.Database, cantools.database.load_file(str(DBC_PATH)))
_MSGS = [_DB.get_message_by_frame_id(DEFAULT_BASE_ID + k) for k in range(3)]
GYRO_LSB_RAD = _MSGS[0].get_signal_by_name("DeltaAngle").scale
ACCEL_LSB_MPS = _MSGS[0].get_signal_by_name("DeltaVelocity").scale


def frame_crc(arbitration_id: int, data: bytes | bytearray) -> int:
    """CRC-8/SAE-J1850 over the 2-byte little-endian id and the first 7 data bytes."""
    return crc8_sae_j1850(arbitration_id.to_bytes(2, "little") + bytes(data[:7]))


class Encoder:
    """Increments -> CAN frames (three per sample), remainder carried between samples."""

    def __init__(self, base_id: int = DEFAULT_BASE_ID, counter_start: int = 0) -> None:
        self.base_id = base_id
        self.counter = counter_start % COUNTER_MODULUS
        self._gyro = CarryQuantizer(GYRO_LSB_RAD, 3)
        self._accel = CarryQuantizer(ACCEL_LSB_MPS, 3)

    def encode(self, dtheta_rad: np.ndarray, dv_mps: np.ndarray,
               valid: bool = True) -> list[can.Message]:
        g = self._gyro(dtheta_rad).tolist()
        a = self._accel(dv_mps).tolist()
        out: list[can.Message] = []
        for gs, as_ in zip(g, a):
            for axis, msg in enumerate(_MSGS):
                data = bytearray(msg.encode(
                    {"DeltaAngle": gs[axis], "DeltaVelocity": as_[axis],
                     "GyroValid": int(valid), "AccelValid": int(valid),
                     "Counter": self.counter, "Crc": 0}, scaling=False))
                frame_id = self.base_id + axis
                data[7] = frame_crc(frame_id, data)
                out.append(can.Message(arbitration_id=frame_id, data=bytes(data),
                                       is_extended_id=False))
            self.counter = (self.counter + 1) % COUNTER_MODULUS
        return out


def encode(dtheta_rad: np.ndarray, dv_mps: np.ndarray, base_id: int = DEFAULT_BASE_ID,
           counter_start: int = 0) -> list[can.Message]:
    """Frames for one run of samples (remainder carried within the run)."""
    return Encoder(base_id, counter_start).encode(dtheta_rad, dv_mps)


class Decoder:
    """CAN frames -> samples. ``feed(messages) -> ImuBatch``; counts in ``health``
    (``frames`` = samples accepted; CAN frame counts in ``health.extra``)."""

    protocol = "can-imu"

    def __init__(self, rate_hz: float = 200.0, base_id: int = DEFAULT_BASE_ID) -> None:
        self.rate_hz = float(rate_hz)
        self.base_id = base_id
        self.health = ImuHealth()
        self.health.extra.update(can_frames=0, other_frames=0)
        self._set_counter: int | None = None
        self._parts: dict[int, dict] = {}
        self._last_counter: int | None = None
        self._last_index = -1

    def feed(self, messages: list[can.Message]) -> ImuBatch:
        rows: list[tuple] = []
        for msg in messages:
            axis = msg.arbitration_id - self.base_id
            if msg.is_extended_id or not 0 <= axis < 3 or len(msg.data) != 8:
                self.health.extra["other_frames"] += 1
                continue
            self.health.extra["can_frames"] += 1
            self.health.bytes_received += 8
            data = bytes(msg.data)
            if frame_crc(msg.arbitration_id, data) != data[7]:
                self.health.crc_errors += 1
                continue
            sig = cast(dict[str, int], _MSGS[axis].decode(data, scaling=False))
            counter = int(sig["Counter"])
            if counter != self._set_counter:
                self._set_counter, self._parts = counter, {}
            self._parts[axis] = sig
            if len(self._parts) == 3:
                rows.append(self._complete(counter))
                self._set_counter, self._parts = None, {}
        if not rows:
            return ImuBatch.empty(self.rate_hz)
        index, counters, g, a, status = zip(*rows)
        return ImuBatch(index=np.array(index, np.int64),
                        dtheta_rad=np.array(g, np.float64) * GYRO_LSB_RAD,
                        dv_mps=np.array(a, np.float64) * ACCEL_LSB_MPS,
                        status=np.array(status, np.uint8), counter=np.array(counters, np.int64),
                        temperature_c=np.full(len(rows), np.nan), rate_hz=self.rate_hz)

    def _complete(self, counter: int) -> tuple:
        step = 1
        if self._last_counter is not None:
            step = (counter - self._last_counter) % COUNTER_MODULUS or COUNTER_MODULUS
        self.health.lost_samples += step - 1
        self.health.frames += 1
        self._last_counter = counter
        self._last_index += step
        parts = [self._parts[k] for k in range(3)]
        gyro_ok = all(p["GyroValid"] for p in parts)
        accel_ok = all(p["AccelValid"] for p in parts)
        status = (0x07 if gyro_ok else 0) | (0x70 if accel_ok else 0)
        return (self._last_index, counter, [int(p["DeltaAngle"]) for p in parts],
                [int(p["DeltaVelocity"]) for p in parts], status)
