"""The compiled scanner behind the kvh1750 and stim300 stream decoders (framing.py).

One call walks the pending bytes once, in order, exactly as the counting rules of
docs/protocols.md read (the byte-at-a-time reference in tests/test_codec_fuzz.py): at a
header with a complete frame after it, a good CRC accepts the frame and the scan jumps
past it; a bad one is a CRC error unless it starts inside the last counted rejected
span, and the scan goes on one byte later. Each accepted frame is then a sample, a
duplicate (the same counter as the frame before), a bad frame (a counter outside the
protocol's range) or an invalid sample (a value not finite, or its own status flags a
sensor invalid), and the counter gives the sample slot. The cost per call is small and
fixed, so a stream fed in 4 KiB chunks decodes as fast as one fed whole.

``state`` (int64, ``ST_*``) carries everything from one call to the next; the bytes not
yet scanned (fewer than one frame) stay with the caller.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from drivers.imu.crc import CRC32_MPEG2_TABLE

KVH1750, STIM300 = 0, 1
LAYOUT = {KVH1750: (36, 128), STIM300: (38, 256)}  # frame length, counter modulus

# state slots
(ST_OFFSET, ST_REJ_END, ST_PREV_END, ST_LAST_COUNTER, ST_LAST_INDEX, ST_FRAMES,
 ST_CRC_ERRORS, ST_RESYNCS, ST_LOST, ST_SKIPPED, ST_INVALID, ST_DUPLICATES,
 ST_BAD_COUNTER, ST_LAST_BAD_INDEX, ST_LAST_BAD_SENSORS, ST_LAST_BAD_WHY) = range(16)
N_STATE = 16
WHY_FLAG, WHY_NONFINITE = 1, 2
ALL_VALID = 0x77  # ImuBatch.status: bits 0-2 gyro x/y/z valid, bits 4-6 accel x/y/z


def new_state() -> np.ndarray:
    state = np.zeros(N_STATE, np.int64)
    state[ST_PREV_END] = state[ST_LAST_COUNTER] = state[ST_LAST_BAD_INDEX] = -1
    state[ST_LAST_INDEX] = -1
    return state




def _slicing_by_4(table: np.ndarray) -> np.ndarray:
    """(4, 256) int64: row k is the register after a byte b and k zero bytes, so one
    32-bit word is four lookups instead of four dependent byte steps."""
    rows = [table.astype(np.int64)]
    for _ in range(3):
        prev = rows[-1]
        rows.append(((prev << 8) & 0xFFFFFFFF) ^ rows[0][prev >> 24])
    return np.stack(rows)


CRC_TABLE = _slicing_by_4(CRC32_MPEG2_TABLE)
# 2^(e - 150) for a float32's biased exponent e (e = 0: the subnormals' 2^-149): the
# value of a mantissa with its leading bit is mantissa x F32_SCALE[e], exactly
F32_SCALE = np.ldexp(1.0, np.arange(256) - 150)
F32_SCALE[0] = F32_SCALE[1]
# helpers called from compiled code only: no Python or C entry points to compile
HELPER = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}
GYRO_LSB_STIM300 = 2.0**-21 * np.pi / 180.0  # rad (stim300.GYRO_LSB_RAD)


@njit(cache=True, nogil=True, **HELPER)
def counter_slot(state: np.ndarray, counter: int, modulus: int, last_counter: int,
                 last_index: int, lost: int, duplicates: int) -> int:
    """The sample slot of an accepted frame from its counter (``modulus`` values), or -1
    for a duplicate of the frame before (counted, dropped). The gap to the last counter
    counts the lost slots. The other arguments name the slots of ``state`` that hold the
    last counter (-1 before the first frame), the last slot and the two counts."""
    last = state[last_counter]
    step = 1
    if last >= 0:
        step = (counter - last) % modulus
        if step == 0:
            state[duplicates] += 1
            return -1
    state[lost] += step - 1
    state[last_counter] = counter
    index = state[last_index] + step
    state[last_index] = index
    return index


@njit(cache=True, nogil=True, inline="always", **HELPER)
def crc32_mpeg2_at(buf, i, n_bytes, table):
    """CRC-32/MPEG-2 of ``buf[i:i + n_bytes]`` (``table``: CRC_TABLE), as an int64: a
    big-endian word at a time, then the bytes left over one by one. Inlined into its
    callers, so that their constant ``n_bytes`` unrolls the loop."""
    crc = np.int64(0xFFFFFFFF)
    n_words = n_bytes // 4
    for w in range(n_words):
        j = i + 4 * w
        x = crc ^ ((np.int64(buf[j]) << 24) | (np.int64(buf[j + 1]) << 16)
                   | (np.int64(buf[j + 2]) << 8) | np.int64(buf[j + 3]))
        crc = (table[3, (x >> 24) & 0xFF] ^ table[2, (x >> 16) & 0xFF]
               ^ table[1, (x >> 8) & 0xFF] ^ table[0, x & 0xFF])
    for j in range(i + 4 * n_words, i + n_bytes):
        crc = ((crc << 8) & 0xFFFFFFFF) ^ table[0, ((crc >> 24) ^ buf[j]) & 0xFF]
    return crc


@njit(cache=True, nogil=True, **HELPER)
def _crc_ok(buf, i, kind, table):
    if kind == KVH1750:
        stop = 32
    else:
        stop = 34
    crc = crc32_mpeg2_at(buf, i, stop, table)
    if kind == STIM300:  # two zero bytes of padding to a multiple of 4
        for _ in range(2):
            crc = ((crc << 8) & 0xFFFFFFFF) ^ table[0, (crc >> 24) & 0xFF]
    got = ((np.int64(buf[i + stop]) << 24) | (np.int64(buf[i + stop + 1]) << 16)
           | (np.int64(buf[i + stop + 2]) << 8) | np.int64(buf[i + stop + 3]))
    return crc == got


@njit(cache=True, nogil=True, **HELPER)
def _float32_be(buf, i, scale):
    """The big-endian IEEE 754 single at ``buf[i:i + 4]``, exactly, as a float64
    (``scale``: F32_SCALE). Written out, not a float32 view of a word: a view's compile
    costs a first run more than this, and its memory round trip slows the loop."""
    bits = ((np.int64(buf[i]) << 24) | (np.int64(buf[i + 1]) << 16)
            | (np.int64(buf[i + 2]) << 8) | np.int64(buf[i + 3]))
    e = (bits >> 23) & 0xFF
    m = bits & 0x7FFFFF
    if e == 0xFF:
        v = np.inf if m == 0 else np.nan
    elif e == 0:  # zero and subnormals
        v = float(m) * scale[0]
    else:
        v = float(m | 0x800000) * scale[e]
    return -v if bits >> 31 else v


@njit(cache=True, nogil=True, **HELPER)
def _int24(buf, i):
    v = (np.int64(buf[i]) << 16) | (np.int64(buf[i + 1]) << 8) | np.int64(buf[i + 2])
    return (v ^ 0x800000) - 0x800000


def scan(buf: np.ndarray, state: np.ndarray, kind: int, accel_scale: float) -> tuple:
    """Scan ``buf``; return (bytes consumed, index, dtheta, dv, status, counter,
    temperature) of the samples found. ``accel_scale``: kvh1750 g to m/s per sample, or
    the stim300 accel LSB in m/s. The arrays are made here, not in the compiled loop:
    numba's allocations would add half of its compile on a first run."""
    cap = buf.shape[0] // LAYOUT[kind][0] + 1
    index, dth, dv = np.empty(cap, np.int64), np.empty((cap, 3)), np.empty((cap, 3))
    status, counter, temp = np.empty(cap, np.uint8), np.empty(cap, np.int64), np.empty(cap)
    used, m = _scan(buf, state, kind, accel_scale, index, dth, dv, status, counter, temp)
    return used, index[:m], dth[:m], dv[:m], status[:m], counter[:m], temp[:m]


@njit(cache=True, nogil=True, no_cfunc_wrapper=True)
def _scan(buf, state, kind, accel_scale, out_index, out_dth, out_dv, out_status,
          out_counter, out_temp):
    """The loop of ``scan``, into its arrays; returns (bytes consumed, samples written)."""
    n = buf.shape[0]
    if kind == KVH1750:
        length, modulus = 36, 128
    else:
        length, modulus = 38, 256
    table = CRC_TABLE
    off = state[ST_OFFSET]
    m = 0
    i = np.int64(0)  # not a literal: _crc_ok gets one signature
    while i + length <= n:
        if kind == KVH1750:
            is_header = (buf[i] == 0xFE and buf[i + 1] == 0x81 and buf[i + 2] == 0xFF
                         and buf[i + 3] == 0x55)
        else:
            is_header = buf[i] == 0x93
        if not is_header:
            i += 1
            continue
        if not _crc_ok(buf, i, kind, table):
            if off + i >= state[ST_REJ_END]:
                state[ST_CRC_ERRORS] += 1
                state[ST_REJ_END] = off + i + length
            i += 1
            continue
        # an accepted frame: stream sync first
        a = off + i
        prev = state[ST_PREV_END]
        if prev < 0:
            state[ST_SKIPPED] += a
        elif a > prev:
            state[ST_RESYNCS] += 1
            state[ST_SKIPPED] += a - prev
        state[ST_PREV_END] = a + length
        # then the sample: fields
        if kind == KVH1750:
            counter = np.int64(buf[i + 29])
            status = np.int64(buf[i + 28]) & ALL_VALID
            t = (np.int64(buf[i + 30]) << 8) | np.int64(buf[i + 31])
            temp = float((t ^ 0x8000) - 0x8000)
        else:
            counter = np.int64(buf[i + 31])
            status = np.int64((0x07 if buf[i + 10] == 0 else 0)
                              | (0x70 if buf[i + 20] == 0 else 0))
            temp = np.nan
        i += length
        if counter >= modulus:
            state[ST_BAD_COUNTER] += 1
            continue
        index = counter_slot(state, counter, modulus, ST_LAST_COUNTER, ST_LAST_INDEX, ST_LOST,
                             ST_DUPLICATES)
        if index < 0:
            continue
        # values
        bad = 0
        for j in range(3):
            if kind == KVH1750:
                g = _float32_be(buf, i - length + 4 + 4 * j, F32_SCALE)
                f = _float32_be(buf, i - length + 16 + 4 * j, F32_SCALE) * accel_scale
            else:
                g = _int24(buf, i - length + 1 + 3 * j) * GYRO_LSB_STIM300
                f = _int24(buf, i - length + 11 + 3 * j) * accel_scale
            if not np.isfinite(g):
                bad |= 1 << j
            if not np.isfinite(f):
                bad |= 0x10 << j
            out_dth[m, j] = g
            out_dv[m, j] = f
        flagged = ALL_VALID & ~status
        if bad or flagged:
            state[ST_INVALID] += 1
            state[ST_LAST_BAD_INDEX] = index
            state[ST_LAST_BAD_SENSORS] = bad | flagged
            state[ST_LAST_BAD_WHY] = (WHY_NONFINITE if bad else 0) | (WHY_FLAG if flagged else 0)
            continue
        out_index[m] = index
        out_status[m] = status
        out_counter[m] = counter
        out_temp[m] = temp
        m += 1
        state[ST_FRAMES] += 1
    return i, m


SENSOR_NAMES = ("gyro x", "gyro y", "gyro z", "", "accel x", "accel y", "accel z")


def sensors_text(bits: int) -> str:
    """Status-style bits (0-2 gyro, 4-6 accel) -> ``"gyro y, accel z"``."""
    return ", ".join(name for k, name in enumerate(SENSOR_NAMES) if name and bits >> k & 1)
