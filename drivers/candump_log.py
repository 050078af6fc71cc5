"""A candump log (``raw/imu.log``, ``candump -L`` lines) read as blocks of frames.

python-can's ``CanutilsLogReader`` makes one Message per line, about 5 us a line, which
made a CAN recording replay several times slower than a serial one. ``CandumpLog``
reads the line a standard 8-byte data frame has, ``(time) channel iii#dddddddddddddddd``
with an optional `` R`` or `` T``, with numpy over a block of lines, and hands every
other line (extended, remote, error and FD frames, other lengths, odd spacing, a
carriage return) to python-can's reader, one line at a time, so each gives the frames
python-can gives, in file order. The time and the channel, which a replay does not use,
are read for their shape only (``(...)``, a space, a name): a line python-can would
refuse for them alone still gives its frame. A line python-can cannot read is counted
(``unreadable``) and gives no frame, as a serial frame with a bad CRC gives no sample.

Frames come as (ids, extended, (n, 8) data) arrays, the can-imu decoder's input: a
frame whose data is not 8 bytes long has id -1 (``can_imu_codec.frames_of``).
"""

from __future__ import annotations

import io
from collections import deque
from pathlib import Path
from typing import IO

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

CHUNK_BYTES = 1 << 20  # the bytes read at a time (about 24 000 lines)
Frames = tuple[np.ndarray, np.ndarray, np.ndarray]  # ids, extended, (n, 8) data

_DIRECTION = np.zeros(256, bool)  # the "R" or "T" after a frame
_DIRECTION[list(b"RrTt")] = True
_MIN_BODY = 26  # "(0) c iii#" and 16 data digits
_DIGITS = [0, 1, 2, 3, *range(5, 21)]  # of " iii#dddddddddddddddd": all but the '#'
_PAD = 24  # bytes past a chunk's end, so every line's frame window is inside


def _rows(a: np.ndarray, begin: np.ndarray, width: int) -> np.ndarray:
    """(n, width): the bytes a[b:b + width] for each b of ``begin`` (a copy); ``a``
    holds ``width`` bytes of padding past the last one read."""
    return sliding_window_view(a, width)[begin]


def _fast_lines(a: np.ndarray, n: int, starts: np.ndarray, ends: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ok, ids, data) of each line a[starts:ends] (``a``: n bytes, then _PAD of
    padding): ok where the line is a standard 8-byte data frame in the recorder's
    layout, with its id and data there."""
    length = ends - starts
    suffix = (length >= 2) & (a[np.maximum(ends - 2, 0)] == 0x20) \
        & _DIRECTION.take(a[np.maximum(ends - 1, 0)])
    body_end = ends - 2 * suffix
    ok = body_end - starts >= _MIN_BODY
    id_at = np.maximum(body_end - 21, 0)  # the space before the id
    frame = _rows(a, id_at, 21)  # " iii#dddddddddddddddd"
    ok &= (a[starts] == 0x28) & (frame[:, 0] == 0x20) & (frame[:, 4] == 0x23)
    # then "(time) channel": a replay uses neither, so only their shape is read
    spaces = np.flatnonzero(a[:n] == 0x20)
    first = spaces[np.minimum(np.searchsorted(spaces, starts), spaces.shape[0] - 1)] \
        if spaces.shape[0] else np.full_like(starts, n)
    ok &= (first > starts + 2) & (first < id_at - 1)
    ok &= a[np.where(ok, first - 1, 0)] == 0x29
    digits = frame[:, _DIGITS]  # "0iii" and the data's digits: 10 bytes of hex
    digits[:, 0] = 0x30
    ids, data = np.full(ok.shape[0], -1, np.int64), np.zeros((ok.shape[0], 8), np.uint8)
    rows = np.flatnonzero(ok)
    values = _from_hex(digits[rows])
    if values is None:  # some line's digits are not all hex: find which (rare)
        ok &= _all_hex(digits)
        rows = np.flatnonzero(ok)
        values = _from_hex(digits[rows])
        assert values is not None
    ids[rows] = (values[:, 0].astype(np.int64) << 8) | values[:, 1]
    data[rows] = values[:, 2:]
    return ok, ids, data


def _from_hex(digits: np.ndarray) -> np.ndarray | None:
    """(n, 10) bytes of (n, 20) ASCII hex digits; None if one is not a hex digit."""
    try:
        raw = bytes.fromhex(digits.tobytes().decode("ascii"))
    except ValueError:  # UnicodeDecodeError is one
        return None
    if len(raw) != 10 * digits.shape[0]:  # fromhex skipped whitespace
        return None
    return np.frombuffer(raw, np.uint8).reshape(-1, 10)


def _all_hex(digits: np.ndarray) -> np.ndarray:
    """Whether each row of ASCII bytes holds hex digits only."""
    number = digits - np.uint8(0x30)
    letter = (digits | np.uint8(0x20)) - np.uint8(0x61)  # a-f and A-F: 0..5
    return np.asarray(((number < 10) | (letter < 6)).all(axis=1))


def _python_can_line(raw: bytes) -> tuple[list, bool]:
    """The Messages python-can's reader makes of one line, and whether it read it all."""
    import can

    msgs: list = []
    try:
        text = raw.decode("utf-8")
        for msg in can.CanutilsLogReader(io.StringIO(text, newline=None)):
            msgs.append(msg)
    except (ValueError, IndexError):  # UnicodeDecodeError is a ValueError
        return msgs, False
    return msgs, True


def parse(chunk: bytes) -> tuple[Frames, int]:
    """The frames of whole lines ``chunk`` (the last may lack its newline), in order,
    and how many lines gave none that python-can could read."""
    from drivers.imu.can_imu_codec import frames_of

    n = len(chunk)
    a = np.frombuffer(chunk + bytes(_PAD), np.uint8)
    newlines = np.flatnonzero(a[:n] == 0x0A)
    starts = np.concatenate(([0], newlines + 1))
    ends = np.concatenate((newlines, [n]))
    if starts[-1] == n:  # the chunk ends with its newline
        starts, ends = starts[:-1], ends[:-1]
    ok, ids, data = _fast_lines(a, n, starts, ends)
    returns = np.flatnonzero(a[:n] == 0x0D)  # a line break too, to python-can's reader
    if returns.shape[0]:
        ok[np.searchsorted(starts, returns, side="right") - 1] = False
    ext = np.zeros(ids.shape[0], bool)
    odd = np.flatnonzero(~ok)
    if odd.shape[0] == 0:
        return (ids, ext, data), 0
    pieces: list[Frames] = []
    unreadable, done = 0, 0
    for i in odd.tolist():
        if i > done:
            pieces.append((ids[done:i], ext[done:i], data[done:i]))
        done = i + 1
        raw = chunk[int(starts[i]):int(ends[i])]
        if not raw.strip():
            continue  # python-can skips blank lines
        msgs, whole = _python_can_line(raw)
        unreadable += not whole
        if msgs:
            pieces.append(frames_of(msgs))
    pieces.append((ids[done:], ext[done:], data[done:]))
    joined = tuple(np.concatenate([p[k] for p in pieces]) for k in range(3))
    return (joined[0], joined[1], joined[2]), unreadable


class CandumpLog:
    """The frames of a candump log file, ``read`` at most so many at a time."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.unreadable = 0  # lines that gave no frame python-can could read
        self._file: IO[bytes] | None = open(self.path, "rb")  # noqa: SIM115
        self._rest = b""  # a line not yet ended
        self._ready: deque[Frames] = deque()
        self._held = 0  # frames in _ready

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
        self._file = None

    def read(self, max_frames: int) -> Frames | None:
        """Up to ``max_frames`` frames, in file order; None at the end of the file."""
        while self._held < max_frames and self._file is not None:
            self._fill()
        if not self._held:
            return None
        taken: list[Frames] = []
        want = max_frames
        while want and self._ready:
            ids, ext, data = self._ready.popleft()
            if ids.shape[0] > want:
                self._ready.appendleft((ids[want:], ext[want:], data[want:]))
                ids, ext, data = ids[:want], ext[:want], data[:want]
            taken.append((ids, ext, data))
            want -= ids.shape[0]
        got = max_frames - want
        self._held -= got
        if len(taken) == 1:
            return taken[0]
        return (np.concatenate([t[0] for t in taken]), np.concatenate([t[1] for t in taken]),
                np.concatenate([t[2] for t in taken]))

    def _fill(self) -> None:
        assert self._file is not None
        block = self._file.read(CHUNK_BYTES)
        if not block:
            chunk, self._rest = self._rest, b""
            self.close()
        else:
            cut = block.rfind(b"\n") + 1
            if not cut:  # no line ends here yet
                self._rest += block
                return
            chunk, self._rest = self._rest + block[:cut], block[cut:]
        if chunk:
            frames, bad = parse(chunk)
            self.unreadable += bad
            if frames[0].shape[0]:
                self._ready.append(frames)
                self._held += frames[0].shape[0]
