"""CarryQuantizer: the carried remainder, and block running totals that do not depend on
how the stream is cut into calls."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.imu import can_imu_codec
from drivers.imu.quantize import CarryQuantizer

# increments (in LSB) whose float running total rounds one way summed in one go and the
# other way summed from a cut after the third
TIPPING = [0.4, 0.8, 0.5, 0.1, 0.7, 0.7]


def _cut(q: CarryQuantizer, units: np.ndarray, sizes: list[int]) -> np.ndarray:
    out, k = [], 0
    for n in sizes:
        out.append(q(units[k:k + n]))
        k += n
    assert k == len(units)
    return np.vstack(out)


def _random_cuts(rng: np.random.Generator, total: int, most: int) -> list[int]:
    sizes: list[int] = []
    while sum(sizes) < total:
        sizes.append(min(int(rng.integers(1, most)), total - sum(sizes)))
    return sizes


def test_plain_running_total_depends_on_the_cut():
    u = np.array(TIPPING)[:, None]
    whole = CarryQuantizer(1.0, 1)(u)
    cut = _cut(CarryQuantizer(1.0, 1), u, [3, 3])
    assert not np.array_equal(whole, cut)
    # either way the counts sum to the rounded total
    assert whole.sum() == cut.sum() == round(sum(TIPPING))


def test_block_totals_are_the_same_however_the_stream_is_cut():
    rng = np.random.default_rng(5)
    u = np.vstack([np.array(TIPPING)[:, None]] * 40 + [rng.uniform(-3, 3, (397, 1))])
    u = np.hstack([u, u[::-1] * 7.3])
    block = 6
    # the reference: one plain call per block, each block a call of its own
    ref = _cut(CarryQuantizer(1.0, 2), u, [block] * (len(u) // block) + [len(u) % block])
    for _ in range(30):
        got = _cut(CarryQuantizer(1.0, 2, block), u, _random_cuts(rng, len(u), 40))
        np.testing.assert_array_equal(got, ref)
    # still the carried remainder: the running sum stays within half an LSB of the truth
    err = np.abs(np.cumsum(ref - u, axis=0))
    assert err.max() <= 0.5 + 1e-9


def test_block_size_must_be_positive():
    with pytest.raises(ValueError, match="block_samples"):
        CarryQuantizer(1.0, 3, 0)


def test_canimu_frames_do_not_depend_on_the_encoder_calls():
    """The emulator encodes whatever batches the world is stepped in: the frames are the
    same as one call's (tipping increments first, where a plain running total differs)."""
    rng = np.random.default_rng(11)
    tip = np.tile(np.array(TIPPING)[:, None], (50, 3))
    dtheta = np.vstack([tip * can_imu_codec.GYRO_LSB_RAD, rng.normal(0, 1e-4, (1000, 3))])
    dv = np.vstack([tip * can_imu_codec.ACCEL_LSB_MPS, rng.normal(0.049, 0.02, (1000, 3))])
    n = len(dtheta)
    whole_ids, whole = can_imu_codec.Encoder().encode_frames(dtheta, dv)
    for _ in range(5):
        enc, parts, ids, k = can_imu_codec.Encoder(), [], [], 0
        for size in _random_cuts(rng, n, 300):
            i, d = enc.encode_frames(dtheta[k:k + size], dv[k:k + size])
            ids.append(i)
            parts.append(d)
            k += size
        np.testing.assert_array_equal(np.concatenate(ids), whole_ids)
        np.testing.assert_array_equal(np.vstack(parts), whole)
