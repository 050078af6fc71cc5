"""``can-imu`` codec: our three-frame CAN layout, defined in ``can_imu_frames.dbc``
(wire-protocols.md; details in docs/protocols.md).

One sample is three classic 8-byte frames at ``base_id + 0/1/2`` (x, y, z axis). Each
frame carries the axis's delta-angle (int24, 1e-8 rad), delta-velocity (int24, 1e-6 m/s),
two valid bits, a 4-bit rolling counter shared by the three frames, and a CRC-8/SAE-J1850
over the identifier and data bytes 0-6. The encoder carries each rounding remainder into
the next sample. The decoder yields a sample only when all three frames with one counter
arrived with good CRCs; a broken set is one lost sample (found from the counter).

cantools is the definition: the bit layout of every signal (start, length, byte order,
sign, scale) is read from the DBC through cantools once, at import (``Layout``), and
frames are then packed and unpacked for a whole block at a time in numpy, as 64-bit
words. Assembling the sets of three is one compiled pass (``_assemble``). The tests
check both directions against cantools' own per-frame encode and decode.
"""

from __future__ import annotations

from operator import attrgetter
from pathlib import Path

import can
import cantools
import numpy as np
from numba import njit

from drivers.imu.base import ImuBatch, ImuHealth
from drivers.imu.crc import crc8_sae_j1850
from drivers.imu.frame_scan import ALL_VALID, counter_slot, sensors_text
from drivers.imu.quantize import CarryQuantizer

DBC_PATH = Path(__file__).with_name("can_imu_frames.dbc")
DEFAULT_BASE_ID = 0x100
COUNTER_MODULUS = 16
# the encoder's running totals restart every this many samples (drivers/imu/quantize.py),
# so a simulated stream's bytes do not depend on the emulator's batch sizes
QUANT_BLOCK_SAMPLES = 50
SIGNALS = ("DeltaAngle", "DeltaVelocity", "GyroValid", "AccelValid", "Counter", "Crc")
_DB = cantools.database.load_file(str(DBC_PATH))
assert isinstance(_DB, cantools.database.can.Database), DBC_PATH
_MSGS = [_DB.get_message_by_frame_id(DEFAULT_BASE_ID + k) for k in range(3)]
GYRO_LSB_RAD = _MSGS[0].get_signal_by_name("DeltaAngle").scale
ACCEL_LSB_MPS = _MSGS[0].get_signal_by_name("DeltaVelocity").scale


class Layout:
    """Where each signal of one DBC message sits in the frame seen as a 64-bit word."""

    def __init__(self, message: cantools.database.Message) -> None:
        if message.length != 8:
            raise ValueError(f"{message.name}: expected 8 data bytes, the DBC says "
                             f"{message.length}")
        self.name = message.name
        self.shift, self.mask, self.signed, self.big_endian = {}, {}, {}, {}
        self.scale = {}
        for name in SIGNALS:
            sig = message.get_signal_by_name(name)
            if sig.is_float or sig.offset != 0:
                raise ValueError(f"{message.name}.{name}: expected an integer signal "
                                 "without offset")
            if sig.byte_order == "little_endian":
                shift = sig.start
            else:  # cantools' big-endian start is the MSB in its sawtooth bit numbering
                msb = 8 * (sig.start // 8) + (7 - sig.start % 8)
                shift = 64 - (msb + sig.length)
            self.shift[name] = np.uint64(shift)
            self.mask[name] = np.uint64((1 << sig.length) - 1)
            self.signed[name] = bool(sig.is_signed)
            self.big_endian[name] = sig.byte_order == "big_endian"
            self.scale[name] = sig.scale
        self.length = {n: message.get_signal_by_name(n).length for n in SIGNALS}
        self.key = tuple((self.shift[n], self.mask[n], self.signed[n], self.big_endian[n])
                         for n in SIGNALS)

    def unpack(self, name: str, le: np.ndarray, be: np.ndarray) -> np.ndarray:
        """Raw integer values of a signal in frames given as little- and big-endian u64."""
        word = be if self.big_endian[name] else le
        v = ((word >> self.shift[name]) & self.mask[name]).astype(np.int64)
        if self.signed[name]:
            half = np.int64(1) << np.int64(self.length[name] - 1)
            v = (v ^ half) - half
        return v

    def pack(self, values: dict[str, np.ndarray | int], n: int) -> np.ndarray:
        """(n, 8) uint8 frames from raw integer signal values."""
        le = np.zeros(n, np.uint64)
        be = np.zeros(n, np.uint64)
        for name in SIGNALS:
            v = np.asarray(values.get(name, 0), dtype=np.int64)
            bits = (v.astype(np.uint64) & self.mask[name]) << self.shift[name]
            if self.big_endian[name]:
                be |= bits
            else:
                le |= bits
        return (le.view(np.uint8).reshape(n, 8)
                | be.astype(">u8").view(np.uint8).reshape(n, 8))


LAYOUTS = [Layout(m) for m in _MSGS]
_SAME_LAYOUT = all(lay.key == LAYOUTS[0].key for lay in LAYOUTS)
_T8 = np.zeros(256, dtype=np.uint8)
for _i in range(256):
    _c = _i
    for _ in range(8):
        _c = ((_c << 1) ^ 0x1D) if _c & 0x80 else (_c << 1)
        _c &= 0xFF
    _T8[_i] = _c


def frame_crc(arbitration_id: int, data: bytes) -> int:
    """CRC-8/SAE-J1850 over the 2-byte little-endian id and the first 7 data bytes."""
    return crc8_sae_j1850(arbitration_id.to_bytes(2, "little") + bytes(data[:7]))


def frame_crcs(ids: np.ndarray, data: np.ndarray) -> np.ndarray:
    """``frame_crc`` of n frames at once: (n,) ids, (n, 8) data -> (n,) uint8."""
    return _crc8_rows(np.ascontiguousarray(ids, dtype=np.int64),
                      np.ascontiguousarray(data, dtype=np.uint8), _T8)


@njit(cache=True, nogil=True)
def _crc8_rows(ids, data, table):
    out = np.empty(ids.shape[0], np.uint8)
    for k in range(ids.shape[0]):
        crc = table[0xFF ^ (ids[k] & 0xFF)]
        crc = table[crc ^ ((ids[k] >> 8) & 0xFF)]
        for j in range(7):
            crc = table[crc ^ data[k, j]]
        out[k] = crc ^ 0xFF
    return out


class Encoder:
    """Increments -> CAN frames (three per sample), remainder carried between samples."""

    def __init__(self, base_id: int = DEFAULT_BASE_ID, counter_start: int = 0) -> None:
        self.base_id = base_id
        self.counter = counter_start % COUNTER_MODULUS
        self._gyro = CarryQuantizer(GYRO_LSB_RAD, 3, QUANT_BLOCK_SAMPLES)
        self._accel = CarryQuantizer(ACCEL_LSB_MPS, 3, QUANT_BLOCK_SAMPLES)

    def encode_frames(self, dtheta_rad: np.ndarray, dv_mps: np.ndarray,
                      valid: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(3n,) ids and (3n, 8) data bytes, in send order (x, y, z per sample)."""
        g, a = self._gyro(dtheta_rad), self._accel(dv_mps)
        n = len(g)
        counter = (self.counter + np.arange(n)) % COUNTER_MODULUS
        data = np.empty((n, 3, 8), np.uint8)
        ids = np.empty((n, 3), np.int64)
        for axis, lay in enumerate(LAYOUTS):
            ids[:, axis] = self.base_id + axis
            data[:, axis] = lay.pack({"DeltaAngle": g[:, axis], "DeltaVelocity": a[:, axis],
                                      "GyroValid": int(valid), "AccelValid": int(valid),
                                      "Counter": counter}, n)
        flat_ids, flat_data = ids.reshape(-1), data.reshape(-1, 8)
        flat_data[:, 7] = frame_crcs(flat_ids, flat_data)
        self.counter = int((self.counter + n) % COUNTER_MODULUS)
        return flat_ids, flat_data

    def encode(self, dtheta_rad: np.ndarray, dv_mps: np.ndarray,
               valid: bool = True) -> list[can.Message]:
        ids, data = self.encode_frames(dtheta_rad, dv_mps, valid)
        return [can.Message(arbitration_id=i, data=d, is_extended_id=False)
                for i, d in zip(ids.tolist(), map(bytes, data))]


def encode(dtheta_rad: np.ndarray, dv_mps: np.ndarray, base_id: int = DEFAULT_BASE_ID,
           counter_start: int = 0) -> list[can.Message]:
    """Frames for one run of samples (remainder carried within the run)."""
    return Encoder(base_id, counter_start).encode(dtheta_rad, dv_mps)


_ID, _EXT, _DATA = attrgetter("arbitration_id"), attrgetter("is_extended_id"), \
    attrgetter("data")


def frames_of(messages: list[can.Message]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ids, extended, (n, 8) data) of a block of messages; a frame whose data is not 8
    bytes long gets id -1."""
    n = len(messages)
    ids = np.fromiter(map(_ID, messages), np.int64, n)
    ext = np.fromiter(map(_EXT, messages), bool, n)
    datas = list(map(_DATA, messages))
    flat = np.frombuffer(b"".join(datas), np.uint8)
    if len(flat) == 8 * n:
        return ids, ext, flat.reshape(n, 8)
    lens = np.fromiter(map(len, datas), np.int64, n)
    ends = np.cumsum(lens)
    data = np.zeros((n, 8), np.uint8)
    eight = lens == 8
    rows = np.flatnonzero(eight)
    data[rows] = flat[(ends[rows] - 8)[:, None] + np.arange(8)]
    ids = np.where(eight, ids, -1)
    return ids, ext, data


# decoder state slots
(S_SET_COUNTER, S_HAVE, S_LAST_COUNTER, S_LAST_INDEX, S_FRAMES, S_LOST, S_INVALID,
 S_DUPLICATES, S_LAST_BAD_INDEX, S_LAST_BAD_SENSORS) = range(10)
N_STATE = 10


@njit(cache=True, nogil=True)
def _assemble(axis, counter, angle, vel, gvalid, avalid, state, parts, out_index,
              out_counter, out_angle, out_vel):
    """Frames (good CRC, ours) in arrival order -> complete samples; returns how many.
    ``parts`` (3, 4) holds the current set's angle, velocity and valid bits per axis."""
    m = 0
    for k in range(axis.shape[0]):
        c = counter[k]
        if c != state[S_SET_COUNTER]:
            state[S_SET_COUNTER] = c
            state[S_HAVE] = 0
        a = axis[k]
        parts[a, 0] = angle[k]
        parts[a, 1] = vel[k]
        parts[a, 2] = gvalid[k]
        parts[a, 3] = avalid[k]
        state[S_HAVE] |= 1 << a
        if state[S_HAVE] != 7:
            continue
        state[S_SET_COUNTER] = -1
        state[S_HAVE] = 0
        index = counter_slot(state, c, COUNTER_MODULUS, S_LAST_COUNTER, S_LAST_INDEX, S_LOST,
                             S_DUPLICATES)
        if index < 0:
            continue
        flagged = 0
        for j in range(3):
            if parts[j, 2] == 0:
                flagged |= 1 << j
            if parts[j, 3] == 0:
                flagged |= 0x10 << j
        if flagged:
            state[S_INVALID] += 1
            state[S_LAST_BAD_INDEX] = index
            state[S_LAST_BAD_SENSORS] = flagged
            continue
        out_index[m] = index
        out_counter[m] = c
        for j in range(3):
            out_angle[m, j] = parts[j, 0]
            out_vel[m, j] = parts[j, 1]
        m += 1
        state[S_FRAMES] += 1
    return m


class Decoder:
    """CAN frames -> samples. ``feed(messages) -> ImuBatch``; counts in ``health``
    (``frames`` = samples delivered; CAN frame counts in ``health.extra``)."""

    protocol = "can-imu"

    def __init__(self, rate_hz: float = 200.0, base_id: int = DEFAULT_BASE_ID) -> None:
        self.rate_hz = float(rate_hz)
        self.base_id = base_id
        self.health = ImuHealth()
        self.health.extra.update(can_frames=0, other_frames=0, last_invalid=None)
        self._state = np.zeros(N_STATE, np.int64)
        self._state[[S_SET_COUNTER, S_LAST_COUNTER, S_LAST_INDEX, S_LAST_BAD_INDEX]] = -1
        self._parts = np.zeros((3, 4), np.int64)

    def feed(self, messages: list[can.Message]) -> ImuBatch:
        if not len(messages):
            return ImuBatch.empty(self.rate_hz)
        ids, ext, data = frames_of(messages)
        return self.feed_frames(ids, ext, data)

    def feed_frames(self, ids: np.ndarray, extended: np.ndarray,
                    data: np.ndarray) -> ImuBatch:
        """The same from arrays: (n,) ids (-1: not an 8-byte frame), (n,) extended flags,
        (n, 8) data bytes."""
        h, st = self.health, self._state
        axis = ids - self.base_id
        ours = ~extended & (axis >= 0) & (axis < 3)
        n_ours = int(np.count_nonzero(ours))
        h.extra["other_frames"] += len(ids) - n_ours
        h.extra["can_frames"] += n_ours
        h.bytes_received += 8 * n_ours
        if n_ours != len(ids):
            ids, axis, data = ids[ours], axis[ours], data[ours]
        good = frame_crcs(ids, data) == data[:, 7]
        h.crc_errors += len(ids) - int(np.count_nonzero(good))
        if not good.all():
            axis, data = axis[good], data[good]
        le = np.ascontiguousarray(data).view("<u8")[:, 0]
        be = le.byteswap()
        lay = LAYOUTS[0]
        if not _SAME_LAYOUT:
            fields = [np.empty(len(axis), np.int64) for _ in range(5)]
            for a, la in enumerate(LAYOUTS):
                rows = axis == a
                for f, name in zip(fields, SIGNALS[:5]):
                    f[rows] = la.unpack(name, le[rows], be[rows])
        else:
            fields = [lay.unpack(name, le, be) for name in SIGNALS[:5]]
        angle, vel, gvalid, avalid, counter = fields
        cap = len(axis) // 3 + 1
        index, out_counter = np.empty(cap, np.int64), np.empty(cap, np.int64)
        out_angle, out_vel = np.empty((cap, 3), np.int64), np.empty((cap, 3), np.int64)
        m = _assemble(axis.astype(np.int64), counter, angle, vel, gvalid, avalid, st,
                      self._parts, index, out_counter, out_angle, out_vel)
        h.frames = int(st[S_FRAMES])
        h.lost_samples = int(st[S_LOST])
        h.invalid_samples = int(st[S_INVALID])
        h.duplicates = int(st[S_DUPLICATES])
        if st[S_INVALID]:
            bad = int(st[S_LAST_BAD_INDEX])
            h.extra["last_invalid"] = {"index": bad, "time_s": (bad + 1) / self.rate_hz,
                                       "sensors": sensors_text(int(st[S_LAST_BAD_SENSORS])),
                                       "why": "flagged invalid by the IMU's valid bits"}
        return ImuBatch(index=index[:m],
                        dtheta_rad=out_angle[:m].astype(np.float64) * GYRO_LSB_RAD,
                        dv_mps=out_vel[:m].astype(np.float64) * ACCEL_LSB_MPS,
                        status=np.full(m, ALL_VALID, np.uint8), counter=out_counter[:m],
                        temperature_c=np.full(m, np.nan), rate_hz=self.rate_hz)
