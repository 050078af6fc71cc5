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
the encoder then packs a whole block of frames at a time in numpy, as 64-bit words; the
decoder checks each frame's CRC, cuts its signals from its 64-bit words by the same
layouts and assembles the sets of three, in one compiled pass over a block (``_decode``).
The tests check both directions against cantools' own per-frame encode and decode.
"""

from __future__ import annotations

from operator import attrgetter
from pathlib import Path

import can
import cantools
import numpy as np
from numba import njit

from drivers.can_frames import FrameBlock
from drivers.imu.base import ImuBatch, ImuHealth
from drivers.imu.crc import CRC8_SAE_J1850_TABLE, crc8_sae_j1850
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
        # the CRC is checked against data byte 7 (the word's top byte little-endian)
        if self.length["Crc"] != 8 or int(self.shift["Crc"]) != (0 if self.big_endian["Crc"]
                                                                else 56):
            raise ValueError(f"{message.name}.Crc: expected the 8 bits of data byte 7")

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
_T8 = CRC8_SAE_J1850_TABLE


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
    # standard ids only, as a rule: one pass to find out, the flags only if not
    ext = np.fromiter(map(_EXT, messages), bool, n) if any(map(_EXT, messages)) \
        else np.zeros(n, bool)
    datas = list(map(_DATA, messages))
    # a writable copy: a read-only array is another signature of the compiled kernels
    flat = np.frombuffer(bytearray(b"".join(datas)), np.uint8)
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
 S_DUPLICATES, S_LAST_BAD_INDEX, S_LAST_BAD_SENSORS, S_OURS, S_CRC_ERRORS) = range(12)
N_STATE = 12
# the decoded signals, in this order, of each axis's layout (``_layout_arrays``)
_FIELDS = SIGNALS[:5]  # DeltaAngle, DeltaVelocity, GyroValid, AccelValid, Counter


def _layout_arrays(layouts: list[Layout]) -> tuple[np.ndarray, ...]:
    """(3, 5) shift and mask (uint64), length, signed and big-endian (int64) of each
    axis's decoded signals, for the compiled decoder."""
    shift = np.array([[la.shift[f] for f in _FIELDS] for la in layouts], np.uint64)
    mask = np.array([[la.mask[f] for f in _FIELDS] for la in layouts], np.uint64)
    length = np.array([[la.length[f] for f in _FIELDS] for la in layouts], np.int64)
    signed = np.array([[la.signed[f] for f in _FIELDS] for la in layouts], np.int64)
    big = np.array([[la.big_endian[f] for f in _FIELDS] for la in layouts], np.int64)
    return shift, mask, length, signed, big


_LAYOUT_ARRAYS = _layout_arrays(LAYOUTS)


@njit(cache=True, nogil=True)
def _decode(ids, extended, data, base_id, layout, table, state, parts, out_index,
            out_counter, out_angle, out_vel):
    """Frames in arrival order -> complete samples, in one pass; returns how many.
    Frames not ours (another id, extended, id -1) and frames with a bad CRC are counted
    and skipped; the signals are cut from the 64-bit word by the DBC's layout of the
    frame's axis. ``parts`` (3, 4) holds the current set's angle, velocity and valid
    bits per axis."""
    shift, mask, length, signed, big = layout
    values = np.empty(5, np.int64)
    m = 0
    for k in range(ids.shape[0]):
        a = ids[k] - base_id
        if extended[k] or ids[k] < 0 or a < 0 or a >= 3:
            continue
        state[S_OURS] += 1
        fid = ids[k]
        crc = table[0xFF ^ (fid & 0xFF)]
        crc = table[crc ^ ((fid >> 8) & 0xFF)]
        for j in range(7):
            crc = table[crc ^ data[k, j]]
        if (crc ^ 0xFF) != data[k, 7]:
            state[S_CRC_ERRORS] += 1
            continue
        le = np.uint64(0)
        be = np.uint64(0)
        for j in range(8):
            le |= np.uint64(data[k, j]) << np.uint64(8 * j)
            be |= np.uint64(data[k, j]) << np.uint64(56 - 8 * j)
        for f in range(5):
            word = be if big[a, f] else le
            v = np.int64((word >> shift[a, f]) & mask[a, f])
            if signed[a, f]:
                half = np.int64(1) << np.int64(length[a, f] - 1)
                v = (v ^ half) - half
            values[f] = v
        c = values[4]
        if c != state[S_SET_COUNTER]:
            state[S_SET_COUNTER] = c
            state[S_HAVE] = 0
        parts[a, 0] = values[0]
        parts[a, 1] = values[1]
        parts[a, 2] = values[2]
        parts[a, 3] = values[3]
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

    def feed_block(self, block: FrameBlock) -> ImuBatch:
        """The same from a block bus's frames (standard 8-byte frames as arrays)."""
        return self.feed_frames(block.ids, np.zeros(len(block), bool), block.data)

    def feed_frames(self, ids: np.ndarray, extended: np.ndarray,
                    data: np.ndarray) -> ImuBatch:
        """The same from arrays: (n,) ids (-1: not an 8-byte frame), (n,) extended flags,
        (n, 8) data bytes."""
        h, st = self.health, self._state
        ours0, crc0 = int(st[S_OURS]), int(st[S_CRC_ERRORS])
        cap = len(ids) // 3 + 1
        index, out_counter = np.empty(cap, np.int64), np.empty(cap, np.int64)
        out_angle, out_vel = np.empty((cap, 3), np.int64), np.empty((cap, 3), np.int64)
        m = _decode(np.ascontiguousarray(ids, np.int64), np.ascontiguousarray(extended, bool),
                    np.ascontiguousarray(data, np.uint8), np.int64(self.base_id),
                    _LAYOUT_ARRAYS, _T8, st, self._parts, index, out_counter, out_angle,
                    out_vel)
        n_ours = int(st[S_OURS]) - ours0
        h.extra["other_frames"] += len(ids) - n_ours
        h.extra["can_frames"] += n_ours
        h.bytes_received += 8 * n_ours
        h.crc_errors += int(st[S_CRC_ERRORS]) - crc0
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
