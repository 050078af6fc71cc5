"""The stream decoder for fixed-length, header-delimited, CRC-checked IMU frames.

Shared by the ``kvh1750`` and ``stim300`` codecs; the scanning is one compiled pass
(``frame_scan.scan``). Counting rules, also written down in docs/protocols.md:

- ``frames``: frames accepted (header, complete, CRC good) and delivered as samples,
  scanning greedily from the start (a frame starting inside an accepted frame is never
  considered).
- ``crc_errors``: header found, frame complete, CRC bad, not inside an accepted frame;
  candidates inside an already-counted rejected span are not counted again (a rejected
  frame counts once, whatever its payload bytes look like). The search for the next
  accepted frame still restarts one byte after each rejected header.
- ``resyncs``: accepted frames that did not start where the previous accepted frame
  ended (bytes were skipped). Bytes before the first frame (acquiring sync) are
  counted in ``extra["skipped_bytes"]`` only.
- ``duplicates``: an accepted frame with the same counter as the frame before: dropped.
- ``extra["bad_counter_frames"]``: an accepted frame whose counter is outside the
  protocol's range (a bad frame): dropped, its slot shows as lost.
- ``invalid_samples``: an accepted frame with a value that is not finite, or whose own
  status flags a sensor invalid: its slot is kept (no loss), the sample is not
  delivered (a chain bridges it like a lost one). ``extra["last_invalid"]`` names the
  sensors and the slot of the latest one.
- ``lost_samples``: gaps in the frame counter; each skipped count advances the index.
"""

from __future__ import annotations

import numpy as np

from drivers.imu import frame_scan as fs
from drivers.imu.base import ImuBatch, ImuHealth


class FramedDecoder:
    """Stateful stream decoder; subclasses set the layout and the value scales."""

    protocol = ""
    header = b""
    frame_len = 0
    counter_modulus = 256
    kind = fs.KVH1750

    def __init__(self, rate_hz: float = 200.0) -> None:
        self.rate_hz = float(rate_hz)
        self.health = ImuHealth()
        self.health.extra.update(skipped_bytes=0, bad_counter_frames=0, last_invalid=None)
        self._state = fs.new_state()
        self._pending = b""
        self._accel_scale = float(self._accel_lsb())

    def _accel_lsb(self) -> float:
        """The factor from the frame's accel value to m/s over one sample."""
        raise NotImplementedError

    @property
    def bytes_since_frame(self) -> int:
        """Bytes received since the last accepted frame (garbage detection)."""
        end = max(int(self._state[fs.ST_PREV_END]), 0)
        return int(self._state[fs.ST_OFFSET]) + len(self._pending) - end

    def feed(self, data: bytes | bytearray | memoryview) -> ImuBatch:
        """Decode the bytes received so far; keep an incomplete tail for the next call."""
        h, st = self.health, self._state
        h.bytes_received += len(data)
        raw: bytes | bytearray | memoryview = data
        if self._pending:
            raw = self._pending + bytes(data)
        buf = np.frombuffer(raw, dtype=np.uint8)
        used, index, dth, dv, status, counter, temp = fs.scan(buf, st, self.kind,
                                                              self._accel_scale)
        self._pending = bytes(raw[used:])
        st[fs.ST_OFFSET] += used
        counts = st.tolist()  # one conversion to Python ints, not one per count
        h.frames = counts[fs.ST_FRAMES]
        h.crc_errors = counts[fs.ST_CRC_ERRORS]
        h.resyncs = counts[fs.ST_RESYNCS]
        h.lost_samples = counts[fs.ST_LOST]
        h.invalid_samples = counts[fs.ST_INVALID]
        h.duplicates = counts[fs.ST_DUPLICATES]
        h.extra["skipped_bytes"] = counts[fs.ST_SKIPPED]
        h.extra["bad_counter_frames"] = counts[fs.ST_BAD_COUNTER]
        if counts[fs.ST_INVALID]:
            h.extra["last_invalid"] = invalid_note(st, self.rate_hz)
        return ImuBatch(index=index, dtheta_rad=dth, dv_mps=dv, status=status,
                        counter=counter, temperature_c=temp, rate_hz=self.rate_hz)


def invalid_note(state: np.ndarray, rate_hz: float) -> dict:
    """The latest invalid sample: its slot, IMU time, the sensors and why."""
    why = int(state[fs.ST_LAST_BAD_WHY])
    reasons = [text for bit, text in ((fs.WHY_FLAG, "flagged invalid by the IMU's status"),
                                      (fs.WHY_NONFINITE, "not a finite number")) if why & bit]
    index = int(state[fs.ST_LAST_BAD_INDEX])
    return {"index": index, "time_s": (index + 1) / rate_hz,
            "sensors": fs.sensors_text(int(state[fs.ST_LAST_BAD_SENSORS])),
            "why": " and ".join(reasons)}
