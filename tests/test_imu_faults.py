"""The IMU emulator's fault knobs with nothing to corrupt or drop: the frames go out as
they are, less the silence, and the log says so."""

from __future__ import annotations

import numpy as np

from drivers.sim.imu_faults import Faulter, ImuFaults


def test_no_corruption_or_drops_sends_the_frames_as_they_are_less_the_silence():
    rate = 200.0
    faulter = Faulter(ImuFaults(silence_at_s=1.0, silence_s=0.5, seed=3), rate, 4)
    slots = np.arange(400)
    frames = (np.arange(400 * 36) % 251).astype(np.uint8).reshape(400, 36)
    out = [faulter.apply(slots[i:i + 37], frames[i:i + 37]) for i in range(0, 400, 37)]
    t = (slots + 1) / rate
    silent = (t > 1.0) & (t <= 1.5)
    assert np.array_equal(np.concatenate([o for o, _ in out]), frames[~silent])
    assert np.array_equal(np.concatenate([k for _, k in out]), ~silent)
    assert faulter.log.silent == slots[silent].tolist() and faulter.log.dropped == []
    assert faulter.log.sent == 300 and faulter.log.corrupted == []
    assert faulter.silent_slots() == (200, 300)
