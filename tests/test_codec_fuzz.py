"""Hypothesis fuzz of the stream decoders: bit flips, dropped bytes, inserted garbage,
truncation, any chunking. No exception; untouched frames recovered (unless a rebuilt
neighbour overlaps them); no corrupted frame accepted; counts exact (against the
injection, and against a byte-at-a-time reference scanner written from the counting
rules in docs/protocols.md)."""

from __future__ import annotations

import os

import can
import numpy as np
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from drivers.imu import can_imu_codec, kvh1750, stim300
from drivers.imu.base import ImuBatch
from drivers.imu.crc import crc32_mpeg2

# the same examples on every run (a suite run does not fail on a rare new find);
# BENCH_FUZZ_EXPLORE=1 draws new ones each run
FUZZ = settings(max_examples=150, deadline=None,
                derandomize=not os.environ.get("BENCH_FUZZ_EXPLORE"),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

def kvh_ok(frame: bytes) -> bool:
    return crc32_mpeg2(frame[:32]) == int.from_bytes(frame[32:36], "big")

def stim_ok(frame: bytes) -> bool:
    return crc32_mpeg2(frame[:34] + b"\0\0") == int.from_bytes(frame[34:38], "big")

CODECS = {
    "kvh1750": (kvh1750.HEADER, 36, kvh_ok, 29, 128),
    "stim300": (b"\x93", 38, stim_ok, 31, 256),
}

def reference_scan(stream: bytes, codec: str) -> dict:
    """The counting rules, one byte at a time."""
    header, length, ok, counter_at, modulus = CODECS[codec]
    i, rej_end, prev_end, last = 0, 0, None, None
    out: dict = {"accepted": [], "at": [], "crc_errors": 0, "resyncs": 0, "lost_samples": 0}
    while i + length <= len(stream):
        if stream[i:i + len(header)] == header:
            frame = stream[i:i + length]
            if ok(frame):
                out["accepted"].append(frame)
                out["at"].append(i)  # where in the stream
                if prev_end is not None and i > prev_end:
                    out["resyncs"] += 1
                c = frame[counter_at]
                if last is not None:
                    out["lost_samples"] += ((c - last) % modulus or modulus) - 1
                prev_end, last, i = i + length, c, i + length
                continue
            if i >= rej_end:
                out["crc_errors"] += 1
                rej_end = i + length
        i += 1
    return out

def make_frames(codec: str, n: int, seed: int, counter0: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    dtheta, dv = rng.normal(0, 1e-3, (n, 3)), rng.normal(0, 0.1, (n, 3))
    if codec == "kvh1750":
        data, length = kvh1750.encode(dtheta, dv, 200.0, counter_start=counter0), 36
    else:
        data, length = stim300.encode(dtheta, dv, counter_start=counter0), 38
    return [data[k * length:(k + 1) * length] for k in range(n)]

def decode_chunked(codec: str, stream: bytes, cuts: list[int]):
    """Decode in chunks cut anywhere, and in one go; both must agree."""
    make = (lambda: kvh1750.Decoder(200.0)) if codec == "kvh1750" else \
        (lambda: stim300.Decoder(200.0))
    dec, whole = make(), make()
    bounds = sorted({0, len(stream), *[c % (len(stream) + 1) for c in cuts]})
    parts = ImuBatch.concat([dec.feed(stream[a:b]) for a, b in zip(bounds[:-1], bounds[1:])])
    batch = whole.feed(stream)
    np.testing.assert_array_equal(parts.index, batch.index)
    np.testing.assert_array_equal(parts.dtheta_rad, batch.dtheta_rad)
    return dec, whole, batch

mutation = st.tuples(st.sampled_from(["flip", "drop", "insert"]),
                     st.integers(0, 10_000), st.integers(0, 7),
                     st.binary(min_size=1, max_size=50), st.integers(1, 40))

@FUZZ
@given(codec=st.sampled_from(sorted(CODECS)), n=st.integers(1, 40), seed=st.integers(0, 99),
       counter0=st.integers(0, 255), muts=st.lists(mutation, max_size=8),
       truncate=st.integers(0, 60), cuts=st.lists(st.integers(0, 10_000), max_size=6))
# frame 12 loses its last byte, 0xFE, and takes back the next frame's first one (0xFE,
# its header's): frame 12 is whole again, and frame 13 lost to the overlap
@example(codec="kvh1750", n=33, seed=91, counter0=127, muts=[("drop", 1167, 0, b"\0", 1)],
         truncate=0, cuts=[])
def test_any_damage(codec, n, seed, counter0, muts, truncate, cuts):
    frames = make_frames(codec, n, seed, counter0)
    chunks = [bytearray(f) for f in frames]          # per-frame bytes, then garbage after
    touched = set()
    after = {k: b"" for k in range(n)}
    for kind, where, bit, garbage, count in muts:
        k = where % n
        pos = (where // n) % max(len(chunks[k]), 1)
        if kind == "flip" and chunks[k]:
            chunks[k][pos] ^= 1 << bit
            touched.add(k)
        elif kind == "drop":
            del chunks[k][pos:pos + count]
            touched.add(k)
        elif kind == "insert":
            after[k] += garbage
    stream = b"".join(bytes(chunks[k]) + after[k] for k in range(n))
    stream = stream[:max(0, len(stream) - truncate)]
    dec, whole, batch = decode_chunked(codec, stream, cuts)
    ref = reference_scan(stream, codec)
    for d in (dec, whole):
        assert d.health.frames == len(ref["accepted"])
        assert d.health.crc_errors == ref["crc_errors"]
        assert d.health.resyncs == ref["resyncs"]
        assert d.health.lost_samples == ref["lost_samples"]
    originals = set(frames)
    assert all(f in originals for f in ref["accepted"])     # nothing corrupted accepted
    # every untouched frame whose bytes survived truncation is recovered, unless an
    # accepted frame overlaps its bytes (damage next to it can rebuild a neighbour from
    # them: a dropped last byte equal to the next frame's first)
    spans = [(a, a + len(f)) for a, f in zip(ref["at"], ref["accepted"])]
    start = 0
    for k in range(n):
        end = start + len(chunks[k])
        if k not in touched and end <= len(stream):
            overlapped = any(a < end and b > start and (a, b) != (start, end)
                             for a, b in spans)
            assert frames[k] in ref["accepted"] or overlapped, k
        start = end + len(after[k])
    counter_at = CODECS[codec][3]
    assert [f[counter_at] for f in ref["accepted"]] == list(batch.counter)

@FUZZ
@given(codec=st.sampled_from(sorted(CODECS)), n=st.integers(2, 60), seed=st.integers(0, 99),
       flips=st.dictionaries(st.integers(0, 58), st.lists(
           st.tuples(st.integers(1, 37), st.integers(0, 7)), min_size=1, max_size=3),
           max_size=10),
       drops=st.sets(st.integers(0, 58), max_size=10))
def test_counts_match_injection(codec, n, seed, flips, drops):
    """Up to 3 flipped bits per frame (CRC-32 has Hamming distance >= 4 here) outside
    the header, and whole dropped frames: the counts follow from the injection."""
    length = CODECS[codec][1]
    hdr = len(CODECS[codec][0])
    frames = make_frames(codec, n, seed, 0)
    flips = {k: v for k, v in flips.items() if 0 < k < n - 1}  # first and last arrive
    drops = {k for k in drops if 0 < k < n - 1 and k not in flips}
    out, resyncs, run = [], 0, False
    for k in range(n):
        if k in drops:
            continue
        f = bytearray(frames[k])
        for pos, bit in flips.get(k, []):
            f[max(pos % length, hdr)] ^= 1 << bit
        if bytes(f) == frames[k]:
            f[hdr] ^= 1                                      # flips cancelled: flip one
        out.append(bytes(f) if k in flips else frames[k])
        if k in flips:
            run = True
        elif run:
            resyncs, run = resyncs + 1, False
    dec = kvh1750.Decoder(200.0) if codec == "kvh1750" else stim300.Decoder(200.0)
    batch = dec.feed(b"".join(out))
    assert dec.health.crc_errors == len(flips)
    assert dec.health.lost_samples == len(flips) + len(drops)
    assert dec.health.frames == n - len(flips) - len(drops)
    assert dec.health.resyncs == resyncs
    assert sorted(set(range(n)) - set(flips) - drops) == list(batch.index)

@FUZZ
@given(n=st.integers(2, 30), seed=st.integers(0, 99),
       flips=st.dictionaries(st.integers(0, 89), st.tuples(st.integers(0, 63)), max_size=6),
       drops=st.sets(st.integers(0, 89), max_size=6),
       foreign=st.lists(st.tuples(st.integers(0, 89), st.integers(0, 0x7FF),
                                  st.binary(min_size=0, max_size=8)), max_size=5))
def test_canimu_damage(n, seed, flips, drops, foreign):
    rng = np.random.default_rng(seed)
    msgs = can_imu_codec.encode(rng.normal(0, 1e-4, (n, 3)), rng.normal(0, 0.05, (n, 3)))
    last = {0, 1, 2, 3 * (n - 1), 3 * (n - 1) + 1, 3 * (n - 1) + 2}   # first, last arrive
    flips = {k: v for k, v in flips.items() if k < 3 * n and k not in last}
    drops = {k for k in drops if k < 3 * n and k not in last and k not in flips}
    foreign = [f for f in foreign if f[0] < 3 * n and not 0x100 <= f[1] <= 0x102]
    broken = sorted({k // 3 for k in flips} | {k // 3 for k in drops})
    gaps = np.diff([-1, *[b for b in range(n) if b not in broken]])
    assume(np.all(gaps <= 15))                     # the 4-bit counter can see the gap
    out = []
    for k, m in enumerate(msgs):
        for at, fid, data in foreign:
            if at == k:
                out.append(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        if k in drops:
            continue
        if k in flips:
            data = bytearray(m.data)
            bit = flips[k][0]
            data[bit // 8] ^= 1 << (bit % 8)
            m = can.Message(arbitration_id=m.arbitration_id, data=bytes(data),
                            is_extended_id=False)
        out.append(m)
    dec = can_imu_codec.Decoder(200.0)
    batch = dec.feed(out)
    assert dec.health.crc_errors == len(flips)
    assert dec.health.lost_samples == len(broken)
    assert list(batch.index) == [k for k in range(n) if k not in broken]
    assert dec.health.extra["other_frames"] == len(foreign)

def _recrc(codec: str, frame: bytearray) -> None:
    if codec == "kvh1750":
        frame[32:36] = crc32_mpeg2(bytes(frame[:32])).to_bytes(4, "big")
    else:
        frame[34:38] = crc32_mpeg2(bytes(frame[:34]) + b"\0\0").to_bytes(4, "big")

BAD_KINDS = {"kvh1750": ["nan", "inf", "-inf", "flag", "dup", "counter"],
             "stim300": ["flag", "dup"]}

@FUZZ
@given(codec=st.sampled_from(sorted(CODECS)), n=st.integers(3, 60), seed=st.integers(0, 99),
       picks=st.dictionaries(st.integers(1, 58), st.integers(0, 5), max_size=12),
       where=st.integers(0, 8), flags=st.integers(0, 255),
       cuts=st.lists(st.integers(0, 3000), max_size=5))
def test_bad_samples_are_counted_and_never_delivered(codec, n, seed, picks, where, flags,
                                                     cuts):
    """NaN/inf values and status flags (valid CRC): invalid, not delivered, the slot kept;
    a repeated frame: a duplicate, dropped; a counter beyond the protocol's range: a bad
    frame, its slot lost. However the stream is cut into chunks."""
    frames = [bytearray(f) for f in make_frames(codec, n, seed, 0)]
    kinds = BAD_KINDS[codec]
    bad = {k: kinds[v % len(kinds)] for k, v in picks.items() if k < n - 1}
    invalid, dups, lost = set(), 0, set()
    out = []
    for k, f in enumerate(frames):
        kind = bad.get(k)
        if kind in ("nan", "inf", "-inf"):
            value = {"nan": np.nan, "inf": np.inf, "-inf": -np.inf}[kind]
            at = 4 + 4 * (where % 6)                      # any gyro or accel axis
            f[at:at + 4] = np.array(value, ">f4").tobytes()
            invalid.add(k)
        elif kind == "flag":
            if codec == "kvh1750":
                f[28] = flags if flags & 0x77 != 0x77 else flags & ~(1 << (where % 3))
            else:
                f[10 if where % 2 else 20] = flags or 1
            invalid.add(k)
        elif kind == "counter":
            f[29] = 128 + flags % 128
            lost.add(k)
        _recrc(codec, f)
        out.append(bytes(f))
        if kind == "dup":
            out += [bytes(f)] * (1 + where % 2)
            dups += 1 + where % 2
    stream = b"".join(out)
    dec, whole, batch = decode_chunked(codec, stream, cuts)
    for d in (dec, whole):
        assert d.health.invalid_samples == len(invalid)
        assert d.health.duplicates == dups
        assert d.health.lost_samples == len(lost)
        assert d.health.crc_errors == 0 and d.health.resyncs == 0
        assert d.health.frames == n - len(invalid) - len(lost)
    assert list(batch.index) == [k for k in range(n) if k not in invalid | lost]
    assert np.isfinite(batch.dtheta_rad).all() and np.isfinite(batch.dv_mps).all()
    assert (batch.status == 0x77).all()
    if invalid:
        note = whole.health.extra["last_invalid"]
        assert note["index"] == max(invalid) and note["sensors"]

@FUZZ
@given(n=st.integers(3, 40), seed=st.integers(0, 99),
       picks=st.dictionaries(st.integers(1, 38), st.integers(0, 2), max_size=8),
       axis=st.integers(0, 2), cuts=st.lists(st.integers(0, 120), max_size=4))
def test_canimu_bad_samples(n, seed, picks, axis, cuts):
    """can-imu: a set whose valid bits are cleared is invalid (not delivered, slot kept);
    a whole set sent again is a duplicate; however the frames are cut into blocks."""
    rng = np.random.default_rng(seed)
    enc = can_imu_codec.Encoder()
    ids, data = enc.encode_frames(rng.normal(0, 1e-4, (n, 3)), rng.normal(0, 0.05, (n, 3)))
    data = data.copy()
    bad = {k: v for k, v in picks.items() if k < n - 1}
    invalid, dups = set(), 0
    order = []
    for k in range(n):
        rows = [3 * k, 3 * k + 1, 3 * k + 2]
        kind = bad.get(k)
        if kind in (0, 1):
            r = rows[axis]
            data[r, 6] &= 0xFE if kind == 0 else 0xFD        # GyroValid / AccelValid
            data[r, 7] = can_imu_codec.frame_crc(int(ids[r]), bytes(data[r]))
            invalid.add(k)
        order += rows * (2 if kind == 2 else 1)
        dups += kind == 2
    msgs = [can.Message(arbitration_id=int(ids[r]), data=bytes(data[r]),
                        is_extended_id=False) for r in order]
    dec = can_imu_codec.Decoder(200.0)
    bounds = sorted({0, len(msgs), *[c % (len(msgs) + 1) for c in cuts]})
    batch = ImuBatch.concat([dec.feed(msgs[a:b]) for a, b in zip(bounds[:-1], bounds[1:])])
    assert dec.health.invalid_samples == len(invalid)
    assert dec.health.duplicates == dups
    assert dec.health.lost_samples == 0 and dec.health.crc_errors == 0
    assert list(batch.index) == [k for k in range(n) if k not in invalid]
