"""A vectorised decoder for fixed-length, header-delimited, CRC-checked IMU frames.

Shared by the ``kvh1750`` and ``stim300`` codecs. Each ``feed`` finds every header in
the pending bytes with numpy, checks the CRC of every candidate frame in one batch, and
keeps the frames that pass, scanning greedily from the start (a frame starting inside an
accepted frame is ignored). Counting rules, also written down in docs/protocols.md:

- ``frames``: frames accepted.
- ``crc_errors``: header found, frame complete, CRC bad, not inside an accepted frame;
  candidates inside an already-counted rejected span are not counted again (a rejected
  frame counts once, whatever its payload bytes look like). The search for the next
  accepted frame still restarts one byte after each rejected header.
- ``resyncs``: accepted frames that did not start where the previous accepted frame
  ended (bytes were skipped). Bytes before the first frame (acquiring sync) are
  counted in ``extra["skipped_bytes"]`` only.
- ``lost_samples``: gaps in the frame counter; each skipped count advances the index.
"""

from __future__ import annotations

import numpy as np

from drivers.imu.base import ImuBatch, ImuHealth


class FramedDecoder:
    """Stateful stream decoder; subclasses set the layout and parse the fields."""

    protocol = ""
    header = b""
    frame_len = 0
    counter_modulus = 256

    def __init__(self, rate_hz: float = 200.0) -> None:
        self.rate_hz = float(rate_hz)
        self.health = ImuHealth()
        self.health.extra["skipped_bytes"] = 0
        self._buf = np.zeros(0, dtype=np.uint8)
        self._offset = 0            # absolute stream offset of self._buf[0]
        self._next: int | None = None   # absolute end of the last accepted frame
        self._rej_end = 0           # absolute end of the last counted rejected span
        self._last_counter: int | None = None
        self._last_index = -1
        self._hdr = np.frombuffer(self.header, dtype=np.uint8)

    # -- subclass hooks ---------------------------------------------------------------
    def _crc_ok(self, frames: np.ndarray) -> np.ndarray:
        """Bool per row of (n, frame_len) uint8: the frame's CRC checks."""
        raise NotImplementedError

    def _parse(self, frames: np.ndarray) -> dict[str, np.ndarray]:
        """Fields of accepted frames: dtheta_rad, dv_mps, status, counter, temperature_c."""
        raise NotImplementedError

    # -- decoding ---------------------------------------------------------------------
    @property
    def bytes_since_frame(self) -> int:
        """Bytes received since the last accepted frame (garbage detection)."""
        end = self._next if self._next is not None else 0
        return self._offset + len(self._buf) - end

    def _candidates(self, buf: np.ndarray) -> np.ndarray:
        h, n = len(self._hdr), len(buf)
        if n < h:
            return np.zeros(0, dtype=np.int64)
        span = n - h + 1
        pos = np.flatnonzero(buf[:span] == self._hdr[0])
        for k in range(1, h):
            pos = pos[buf[pos + k] == self._hdr[k]]
        return pos

    def _gather(self, buf: np.ndarray, starts: np.ndarray) -> np.ndarray:
        length = self.frame_len
        if len(starts) and np.all(np.diff(starts) == length):
            s0 = int(starts[0])
            return buf[s0:s0 + len(starts) * length].reshape(len(starts), length)
        return np.lib.stride_tricks.sliding_window_view(buf, length)[starts]

    def feed(self, data: bytes | bytearray | memoryview) -> ImuBatch:
        """Decode the bytes received so far; keep an incomplete tail for the next call."""
        new = np.frombuffer(data, dtype=np.uint8)
        self.health.bytes_received += len(new)
        buf = np.concatenate([self._buf, new]) if len(self._buf) else new
        n, length = len(buf), self.frame_len
        fast = self._aligned(buf)
        if fast is not None:
            return fast
        cand = self._candidates(buf)
        done = cand + length <= n
        complete, pending = cand[done], cand[~done]
        if len(complete):
            frames = self._gather(buf, complete)
            ok = self._crc_ok(frames)
            acc = complete[ok]
            if len(acc) > 1 and np.any(np.diff(acc) < length):
                acc = self._greedy(acc, -1)
            self._count_rejected(complete[~ok], acc)
        else:
            frames = np.zeros((0, length), np.uint8)
            ok = np.zeros(0, bool)
            acc = complete
        batch = self._accept(buf, acc, frames[ok] if len(acc) == ok.sum() else None)
        # keep the bytes that may still begin a frame
        acc_end = int(acc[-1]) + length if len(acc) else 0
        pending = pending[pending >= acc_end]
        keep = int(pending[0]) if len(pending) else max(acc_end, n - (len(self._hdr) - 1))
        keep = min(max(keep, 0), n)
        self._buf = buf[keep:].copy()
        self._offset += keep
        return batch

    def _aligned(self, buf: np.ndarray) -> ImuBatch | None:
        """Fast path for the usual case: from the first header on, back-to-back frames
        that all check. Gives exactly what the general scan gives, or None to use it."""
        n, length, h = len(buf), self.frame_len, len(self._hdr)
        first = self._candidates(buf[:min(n, 4 * length)])
        if not len(first):
            return None
        c0 = int(first[0])
        m = (n - c0) // length
        if m < 2:
            return None
        rows = buf[c0:c0 + m * length].reshape(m, length)
        if not (rows[:, :h] == self._hdr).all() or not self._crc_ok(rows).all():
            return None
        acc = c0 + np.arange(m, dtype=np.int64) * length
        batch = self._accept(buf, acc, rows)
        end = c0 + m * length
        pending = self._candidates(buf[end:]) + end
        keep = int(pending[0]) if len(pending) else max(end, n - (h - 1))
        self._buf = buf[keep:].copy()
        self._offset += keep
        return batch

    def _greedy(self, starts: np.ndarray, end: int) -> np.ndarray:
        keep = []
        for s in starts.tolist():
            if s >= end:
                keep.append(s)
                end = s + self.frame_len
        return np.asarray(keep, dtype=np.int64)

    def _count_rejected(self, rej: np.ndarray, acc: np.ndarray) -> None:
        length = self.frame_len
        if len(rej) and len(acc):
            j = np.searchsorted(acc, rej, side="right") - 1
            inside = (j >= 0) & (rej < acc[np.maximum(j, 0)] + length)
            rej = rej[~inside]
        if not len(rej):
            return
        rej_abs = rej + self._offset
        rej_abs = rej_abs[rej_abs >= self._rej_end]
        if not len(rej_abs):
            return
        if np.all(np.diff(rej_abs) >= length):
            counted = rej_abs
        else:
            counted = self._greedy(rej_abs, self._rej_end)
        self.health.crc_errors += len(counted)
        self._rej_end = int(counted[-1]) + length

    def _accept(self, buf: np.ndarray, acc: np.ndarray, frames: np.ndarray | None) -> ImuBatch:
        if not len(acc):
            return ImuBatch.empty(self.rate_hz)
        if frames is None or len(frames) != len(acc):
            frames = self._gather(buf, acc)
        length = self.frame_len
        starts = acc + self._offset
        prev_end = np.empty_like(starts)
        prev_end[1:] = starts[:-1] + length
        if self._next is None:
            prev_end[0] = starts[0]
            self.health.extra["skipped_bytes"] += int(starts[0])
        else:
            prev_end[0] = self._next
        gaps = starts - prev_end
        self.health.resyncs += int(np.count_nonzero(gaps > 0))
        self.health.extra["skipped_bytes"] += int(gaps[gaps > 0].sum())
        self._next = int(starts[-1]) + length
        fields = self._parse(frames)
        counter = fields["counter"].astype(np.int64)
        steps = np.empty_like(counter)
        first = 1 if self._last_counter is None else (counter[0] - self._last_counter)
        steps[0] = first
        steps[1:] = np.diff(counter)
        steps %= self.counter_modulus
        steps[steps == 0] = self.counter_modulus
        if self._last_counter is None:
            steps[0] = 1
        index = self._last_index + np.cumsum(steps)
        self.health.lost_samples += int(steps.sum() - len(steps))
        self.health.frames += len(acc)
        self._last_counter = int(counter[-1])
        self._last_index = int(index[-1])
        return ImuBatch(index=index, dtheta_rad=fields["dtheta_rad"], dv_mps=fields["dv_mps"],
                        status=fields["status"], counter=counter,
                        temperature_c=fields["temperature_c"], rate_hz=self.rate_hz)
