"""kvh1750 float32 outputs: the emulator's encoder carries each rounding remainder, as an
integrating IMU does, so quantisation never accumulates into an angle drift."""

from __future__ import annotations

import numpy as np

from drivers.imu import kvh1750


def _decode(data: bytes):
    return kvh1750.Decoder(200.0).feed(data)


def test_carried_rounding_keeps_the_integrated_angle():
    n = 100_000
    # an azimuth turn at ~11 deg/s plus Earth rate: the same float32 rounding every sample
    dtheta = np.tile([9.6e-4 + 2.9e-7, 3.6e-7, -1.1e-7], (n, 1))
    dv = np.tile([0.0, 9.79 / 200.0, 0.0], (n, 1))
    enc = kvh1750.Encoder(200.0)
    carried = _decode(enc.encode(dtheta[:40_000], dv[:40_000])
                      + enc.encode(dtheta[40_000:], dv[40_000:]))
    plain = _decode(kvh1750.encode(dtheta, dv, 200.0))
    err_carried = np.abs(carried.dtheta_rad.sum(axis=0) - dtheta.sum(axis=0)).max()
    err_plain = np.abs(plain.dtheta_rad.sum(axis=0) - dtheta.sum(axis=0)).max()
    # one float32 ulp of the last sample at most, against ~n/2 ulps without the carry
    assert err_carried < 2.5e-10
    assert err_plain > 1e-6
    # each output is still a float32 within one ulp of the true increment
    assert np.allclose(carried.dtheta_rad, dtheta, rtol=2.5e-7, atol=0)
    dv_err = np.abs(carried.dv_mps.sum(axis=0) - dv.sum(axis=0)).max()
    assert dv_err < 1e-7
    # counters run on across encode calls
    assert np.array_equal(carried.counter, np.arange(n) % kvh1750.COUNTER_MODULUS)
