"""Codec tests against hand-built bytes and an independent bit-at-a-time CRC."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest

from drivers.imu import can_imu_codec, kvh1750, stim300
from drivers.imu.base import ImuBatch
from drivers.imu.crc import crc8_sae_j1850, crc32_mpeg2, crc32_mpeg2_rows


def bitwise_crc32_mpeg2(data: bytes) -> int:
    """Reference CRC-32/MPEG-2, one bit at a time, straight from the definition."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte << 24
        for _ in range(8):
            crc = (crc << 1) ^ 0x04C11DB7 if crc & 0x80000000 else crc << 1
            crc &= 0xFFFFFFFF
    return crc


def bitwise_crc8_j1850(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_crc_check_values():
    assert bitwise_crc32_mpeg2(b"123456789") == 0x0376E6E7
    assert crc32_mpeg2(b"123456789") == 0x0376E6E7
    row = np.frombuffer(b"123456789", np.uint8)[None, :]
    assert int(crc32_mpeg2_rows(row)[0]) == 0x0376E6E7
    assert bitwise_crc8_j1850(b"123456789") == 0x4B
    assert crc8_sae_j1850(b"123456789") == 0x4B


@pytest.mark.parametrize("length", [1, 3, 4, 9, 32, 34, 36, 37])
def test_batch_crc_matches_bitwise(length):
    rows = np.random.default_rng(length).integers(0, 256, (50, length), dtype=np.uint8)
    got = crc32_mpeg2_rows(rows)
    assert [int(x) for x in got] == [bitwise_crc32_mpeg2(r.tobytes()) for r in rows]


def hand_kvh_frame(counter: int) -> bytes:
    body = bytes.fromhex(
        "FE81FF55"
        "3F800000" "C0000000" "3F000000"     # gyro 1.0, -2.0, 0.5 rad
        "3F800000" "00000000" "BF800000"     # accel 1.0, 0.0, -1.0 g
        "77") + bytes([counter]) + bytes.fromhex("FFF6")   # status, counter, -10 deg C
    return body + bitwise_crc32_mpeg2(body).to_bytes(4, "big")


def test_kvh_hand_frame_decodes():
    rate = 250.0
    data = hand_kvh_frame(5) + hand_kvh_frame(6)
    dec = kvh1750.Decoder(rate)
    batch = dec.feed(data)
    assert len(batch) == 2 and dec.health.frames == 2 and dec.health.crc_errors == 0
    np.testing.assert_array_equal(batch.dtheta_rad[0], [1.0, -2.0, 0.5])
    np.testing.assert_array_equal(batch.dv_mps[0], [9.80665 / rate, 0.0, -9.80665 / rate])
    assert batch.status[0] == 0x77 and list(batch.counter) == [5, 6]
    assert batch.temperature_c[0] == -10.0
    np.testing.assert_allclose(batch.time_s, [1 / rate, 2 / rate])


def test_kvh_encoder_matches_hand_bytes():
    rate = 250.0
    out = kvh1750.encode([[1.0, -2.0, 0.5]], [[9.80665 / rate, 0.0, -9.80665 / rate]], rate,
                         counter_start=5, temperature_c=-10)
    assert out == hand_kvh_frame(5)


def test_kvh_round_trip_bit_exact():
    rng = np.random.default_rng(2)
    dtheta, dv = rng.normal(0, 1e-3, (500, 3)), rng.normal(0, 0.05, (500, 3))
    data = kvh1750.encode(dtheta, dv, 200.0, counter_start=120)
    batch = kvh1750.Decoder(200.0).feed(data)
    np.testing.assert_array_equal(batch.dtheta_rad, dtheta.astype(np.float32))
    assert np.max(np.abs(batch.dv_mps - dv)) < 1e-7 * 0.05 * 10
    assert kvh1750.encode(batch.dtheta_rad, batch.dv_mps, 200.0, counter_start=120) == data
    assert list(batch.counter[6:10]) == [126, 127, 0, 1]   # wraps at 128
    assert list(batch.index) == list(range(500))


def test_kvh_encoder_frames_match_struct_layout_and_bitwise_crc():
    """Every field of every frame, packed by ``struct`` from the layout of
    wire-protocols.md, with the bit-at-a-time CRC: values, status and temperature
    per sample, the counter wrapping from a start above 127."""
    import struct

    rng = np.random.default_rng(11)
    n = 300
    dtheta, accel_g = rng.normal(0, 1e-3, (n, 3)), rng.normal(0, 2.0, (n, 3))
    status = rng.integers(0, 256, n)
    temp = rng.uniform(-40.0, 85.0, n)
    data = kvh1750.encode(dtheta, None, 200.0, counter_start=300, status=status,
                          temperature_c=temp, accel_g=accel_g)
    assert len(data) == 36 * n
    for k in range(n):
        body = struct.pack(">I3f3fBBh", 0xFE81FF55, *dtheta[k], *accel_g[k], status[k],
                           (300 + k) % 128, int(np.rint(temp[k])))
        assert data[36 * k:36 * k + 36] == body + struct.pack(">I", bitwise_crc32_mpeg2(body))


def test_kvh_carrying_encoder_is_plain_frames_of_the_carried_values():
    rng = np.random.default_rng(12)
    dtheta, dv = rng.normal(0, 1e-3, (400, 3)), rng.normal(0, 0.05, (400, 3))
    enc = kvh1750.Encoder(200.0, counter_start=100)
    data = enc.encode(dtheta[:150], dv[:150]) + enc.encode(dtheta[150:], dv[150:])
    batch = kvh1750.Decoder(200.0).feed(data)
    assert list(batch.index) == list(range(400)) and batch.counter[0] == 100
    assert enc.counter == (100 + 400) % 128
    assert data == kvh1750.encode(batch.dtheta_rad, batch.dv_mps, 200.0, counter_start=100)
    # the carried remainders: the sums stay within one float32 rounding of the truth
    assert np.max(np.abs(batch.dtheta_rad.sum(axis=0) - dtheta.sum(axis=0))) < 1e-9


def test_kvh_bad_crc_and_gap_counted():
    frames = [hand_kvh_frame(c) for c in range(6)]
    bad = bytearray(frames[2])
    bad[10] ^= 0x01
    stream = frames[0] + frames[1] + bytes(bad) + frames[3] + frames[5]   # frame 4 dropped
    dec = kvh1750.Decoder(200.0)
    batch = dec.feed(stream)
    assert list(batch.counter) == [0, 1, 3, 5]
    assert list(batch.index) == [0, 1, 3, 5]          # lost samples advance time
    assert dec.health.crc_errors == 1 and dec.health.lost_samples == 2
    assert dec.health.resyncs == 1                    # the rejected frame was skipped


def test_kvh_split_anywhere_gives_same_result():
    data = b"\x00\x13" + b"".join(hand_kvh_frame(c) for c in range(10))
    ref = kvh1750.Decoder(200.0).feed(data)
    for cut in range(1, len(data)):
        dec = kvh1750.Decoder(200.0)
        got = ImuBatch.concat([dec.feed(data[:cut]), dec.feed(data[cut:])])
        np.testing.assert_array_equal(got.index, ref.index)
        np.testing.assert_array_equal(got.dtheta_rad, ref.dtheta_rad)
        assert dec.health.frames == 10 and dec.health.crc_errors == 0
        assert dec.health.extra["skipped_bytes"] == 2 and dec.health.resyncs == 0


def test_stim300_hand_datagram():
    body = bytes.fromhex(
        "93"
        "000001" "FFFFFF" "7FFFFF" "00"      # gyro +1, -1, max LSB; status OK
        "400000" "C00000" "000000" "00"      # accel +2^22, -2^22, 0; status OK
        "000000" "000000" "000000" "00"      # inclinometer
        "2A" "0123")                          # counter 42, latency 0x123 us
    crc = bitwise_crc32_mpeg2(body + b"\x00\x00")
    frame = body + crc.to_bytes(4, "big")
    assert len(frame) == 38
    dec = stim300.Decoder(500.0)
    batch = dec.feed(frame)
    lsb = 2.0**-21 * math.pi / 180
    np.testing.assert_array_equal(batch.dtheta_rad[0], [lsb, -lsb, (2**23 - 1) * lsb])
    np.testing.assert_array_equal(batch.dv_mps[0], [1.0, -1.0, 0.0])
    assert batch.counter[0] == 42 and batch.status[0] == 0x77
    assert stim300.pack([[1, -1, 2**23 - 1]], [[2**22, -2**22, 0]], counter_start=42,
                        latency_us=0x123) == frame


def test_stim300_round_trip_and_carry():
    rng = np.random.default_rng(3)
    dtheta = rng.normal(2e-5, 1e-4, (4000, 3))
    dv = rng.normal(0.01, 0.02, (4000, 3))
    enc = stim300.Encoder()
    data = enc.encode(dtheta[:1000], dv[:1000])
    data += enc.encode(dtheta[1000:], dv[1000:])
    batch = stim300.Decoder(200.0).feed(data)
    assert len(batch) == 4000
    # the running sum never drifts more than half an LSB from the truth
    err = np.abs(np.cumsum(batch.dtheta_rad - dtheta, axis=0))
    assert err.max() <= 0.5 * stim300.GYRO_LSB_RAD * (1 + 1e-6)
    err_v = np.abs(np.cumsum(batch.dv_mps - dv, axis=0))
    assert err_v.max() <= 0.5 * 2.0**-22 * (1 + 1e-6)
    counts = np.rint(batch.dtheta_rad / stim300.GYRO_LSB_RAD)
    np.testing.assert_array_equal(batch.dtheta_rad, counts * stim300.GYRO_LSB_RAD)


def hand_can_frame(frame_id: int, angle_raw: int, vel_raw: int, counter: int) -> bytes:
    a = angle_raw & 0xFFFFFF
    v = vel_raw & 0xFFFFFF
    data = bytes([a & 0xFF, a >> 8 & 0xFF, a >> 16, v & 0xFF, v >> 8 & 0xFF, v >> 16,
                  0x03 | counter << 4])
    return data + bytes([bitwise_crc8_j1850(frame_id.to_bytes(2, "little") + data)])


def test_canimu_hand_frames():
    raws = [(1000, -1), (-250000, 123456), (0, -8388608)]
    msgs = [can.Message(arbitration_id=0x100 + k, data=hand_can_frame(0x100 + k, *raws[k], 5),
                        is_extended_id=False) for k in range(3)]
    dec = can_imu_codec.Decoder(200.0)
    batch = dec.feed(msgs)
    assert len(batch) == 1 and batch.counter[0] == 5 and batch.status[0] == 0x77
    np.testing.assert_allclose(batch.dtheta_rad[0], [1e-5, -2.5e-3, 0.0], rtol=1e-15)
    np.testing.assert_allclose(batch.dv_mps[0], [-1e-6, 0.123456, -8.388608], rtol=1e-15)
    enc = can_imu_codec.Encoder(counter_start=5)
    out = enc.encode([[1e-5, -2.5e-3, 0.0]], [[-1e-6, 0.123456, -8.388608]])
    assert [bytes(m.data) for m in out] == [bytes(m.data) for m in msgs]
    assert [m.arbitration_id for m in out] == [0x100, 0x101, 0x102]


def test_canimu_quantisation_and_broken_sets():
    rng = np.random.default_rng(4)
    dtheta, dv = rng.normal(0, 1e-4, (300, 3)), rng.normal(0, 0.05, (300, 3))
    msgs = can_imu_codec.encode(dtheta, dv)
    dec = can_imu_codec.Decoder(200.0)
    batch = dec.feed(msgs)
    assert np.abs(batch.dtheta_rad - dtheta).max() <= 1e-8
    assert np.abs(batch.dv_mps - dv).max() <= 1e-6
    assert np.abs(np.cumsum(batch.dtheta_rad - dtheta, 0)).max() <= 0.5e-8 * (1 + 1e-6)
    # break sample 10 (bad CRC in its y frame) and drop all of sample 20's z frame
    msgs = can_imu_codec.encode(dtheta, dv)
    bad = bytearray(msgs[31].data)
    bad[2] ^= 0x40
    msgs[31] = can.Message(arbitration_id=msgs[31].arbitration_id, data=bytes(bad),
                           is_extended_id=False)
    del msgs[62]
    dec = can_imu_codec.Decoder(200.0)
    batch = dec.feed(msgs)
    assert dec.health.crc_errors == 1 and dec.health.lost_samples == 2
    assert len(batch) == 298 and 10 not in batch.index and 20 not in batch.index
    assert batch.index[-1] == 299


def _random_signals(rng: np.random.Generator, n: int, valid: bool = False) -> dict:
    return {"DeltaAngle": rng.integers(-2**23, 2**23, n),
            "DeltaVelocity": rng.integers(-2**23, 2**23, n),
            "GyroValid": np.ones(n, int) if valid else rng.integers(0, 2, n),
            "AccelValid": np.ones(n, int) if valid else rng.integers(0, 2, n),
            "Counter": np.arange(n) % 16, "Crc": rng.integers(0, 256, n)}


def _decode_sets(layouts, base_id: int, frames: np.ndarray):
    """(n, 3, 8) frames (a sample's x, y, z) through the compiled decoder with these
    layouts: (samples out, state, out angle, out velocity, out counter)."""
    n = len(frames)
    ids = np.tile(base_id + np.arange(3), n)
    data = frames.reshape(-1, 8).copy()
    data[:, 7] = can_imu_codec.frame_crcs(ids, data)
    st = np.zeros(can_imu_codec.N_STATE, np.int64)
    st[[can_imu_codec.S_SET_COUNTER, can_imu_codec.S_LAST_COUNTER,
        can_imu_codec.S_LAST_INDEX, can_imu_codec.S_LAST_BAD_INDEX]] = -1
    out = (np.empty(n, np.int64), np.empty(n, np.int64), np.empty((n, 3), np.int64),
           np.empty((n, 3), np.int64))
    m = can_imu_codec._decode(ids, np.zeros(len(ids), bool), data, np.int64(base_id),
                              can_imu_codec._layout_arrays(list(layouts)), can_imu_codec._T8,
                              st, np.zeros((3, 4), np.int64), *out)
    return m, st, out[2][:m], out[3][:m], out[1][:m], data.reshape(n, 3, 8)


def test_canimu_numpy_layout_is_cantools_both_ways():
    """The block encoder and the compiled decoder read the bit layout from the DBC
    through cantools; on random signal values they agree with cantools' own per-frame
    encode and decode (values, counter, and which valid bit is off)."""
    import cantools

    db = cantools.database.load_file(str(can_imu_codec.DBC_PATH))
    msgs = [db.get_message_by_frame_id(0x100 + axis) for axis in range(3)]
    rng = np.random.default_rng(7)
    n = 500
    for valid in (True, False):
        values = [_random_signals(rng, n, valid) for _ in range(3)]
        frames = np.stack([lay.pack(v, n) for lay, v in zip(can_imu_codec.LAYOUTS, values)],
                          axis=1)
        for axis, msg in enumerate(msgs):
            for k in range(0, n, 7):
                one = {name: int(v[k]) for name, v in values[axis].items()}
                assert bytes(frames[k, axis]) == msg.encode(one, scaling=False)
        m, st, angle, vel, counter, sent = _decode_sets(can_imu_codec.LAYOUTS, 0x100, frames)
        want = [[msg.decode(bytes(sent[k, axis]), scaling=False) for axis, msg
                 in enumerate(msgs)] for k in range(n)]
        good = [k for k in range(n) if all(w["GyroValid"] and w["AccelValid"]
                                           for w in want[k])]
        assert m == len(good) and st[can_imu_codec.S_INVALID] == n - len(good)
        assert angle.tolist() == [[w["DeltaAngle"] for w in want[k]] for k in good]
        assert vel.tolist() == [[w["DeltaVelocity"] for w in want[k]] for k in good]
        assert counter.tolist() == [want[k][0]["Counter"] for k in good]
        if not valid:  # the last flagged sample: which sensors' bits were off
            last = max(set(range(n)) - set(good))
            bits = sum((1 << j) * (not want[last][j]["GyroValid"])
                       + (0x10 << j) * (not want[last][j]["AccelValid"]) for j in range(3))
            assert st[can_imu_codec.S_LAST_BAD_SENSORS] == bits


def test_canimu_layout_follows_a_big_endian_dbc():
    """A Motorola (big-endian) signal layout is read from cantools as well: packed and
    decoded by it, frames agree with cantools."""
    import cantools
    from cantools.database import Message, Signal

    sigs = [Signal("DeltaAngle", 7, 24, "big_endian", True),
            Signal("DeltaVelocity", 31, 24, "big_endian", True),
            Signal("GyroValid", 55, 1, "big_endian", False),
            Signal("AccelValid", 54, 1, "big_endian", False),
            Signal("Counter", 51, 4, "big_endian", False),
            Signal("Crc", 63, 8, "big_endian", False)]
    msg = Message(0x200, "Motorola", 8, sigs)
    cantools.database.Database([msg])  # a valid database
    lay = can_imu_codec.Layout(msg)
    rng = np.random.default_rng(8)
    n = 200
    values = [_random_signals(rng, n, valid=True) for _ in range(3)]
    frames = np.stack([lay.pack(v, n) for v in values], axis=1)
    for k in range(n):
        assert bytes(frames[k, 0]) == msg.encode({m: int(v[k]) for m, v in values[0].items()},
                                                 scaling=False)
    m, _, angle, vel, counter, _ = _decode_sets([lay] * 3, 0x200, frames)
    assert m == n
    assert angle.tolist() == np.stack([v["DeltaAngle"] for v in values], 1).tolist()
    assert vel.tolist() == np.stack([v["DeltaVelocity"] for v in values], 1).tolist()
    assert counter.tolist() == values[0]["Counter"].tolist()


def test_kvh_floats_are_read_exactly_as_numpy_reads_float32():
    """The scanner reads the kvh1750's big-endian floats bit by bit: every finite value
    (zeros, subnormals, the extremes, 200 000 random words) equals numpy's float32 read
    of the same bytes, and infinities and NaNs stay what they are."""
    from numba import njit

    from drivers.imu import frame_scan as fs

    rng = np.random.default_rng(20261216)
    special = [0, 0x80000000, 1, 0x80000001, 0x007FFFFF, 0x00800000, 0x7F7FFFFF,
               0xFF7FFFFF, 0x3F800000, 0xBF800000, 0x7F800000, 0xFF800000, 0x7FC00000]
    words = np.concatenate([rng.integers(0, 2**32, 200_000, dtype=np.uint64),
                            np.array(special, np.uint64)]).astype(np.uint32)
    buf = words.astype(">u4").view(np.uint8)

    @njit
    def read_all(buf, n, scale):
        out = np.empty(n)
        for k in range(n):
            out[k] = fs._float32_be(buf, 4 * k, scale)
        return out

    got = read_all(buf, len(words), fs.F32_SCALE)
    with np.errstate(invalid="ignore"):  # signalling NaN patterns flag their conversion
        ref = words.view(np.float32).astype(np.float64)
    finite = np.isfinite(ref)
    assert np.array_equal(got[finite].view(np.int64), ref[finite].view(np.int64))
    assert np.array_equal(np.isnan(got), np.isnan(ref))
    assert np.array_equal(np.isposinf(got), np.isposinf(ref))
    assert np.array_equal(np.isneginf(got), np.isneginf(ref))
