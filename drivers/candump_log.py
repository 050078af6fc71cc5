"""A candump log (``raw/imu.log``, ``candump -L`` lines) read as blocks of frames.

python-can's ``CanutilsLogReader`` makes one Message per line, about 5 us a line, which
made a CAN recording replay several times slower than a serial one. ``CandumpLog``
reads the line a standard 8-byte data frame has, ``(time) channel iii#dddddddddddddddd``
with an optional `` R`` or `` T``, in a compiled loop over a block of lines, and hands
every other line (extended, remote, error and FD frames, other lengths, odd spacing, a
carriage return) to python-can's reader, one line at a time, so each gives the frames
python-can gives, in file order. The time and the channel, which a replay does not use,
are read for their shape only (``(...)``, a space, a name): a line python-can would
refuse for them alone still gives its frame. A line python-can cannot read is counted
(``unreadable``) and gives no frame, as a serial frame with a bad CRC gives no sample.

Frames come as (ids, extended, (n, 8) data) arrays, the can-imu decoder's input: a
frame whose data is not 8 bytes long has id -1 (``can_imu_codec.frames_of``).

``format_lines`` is the other way, for the recorder (bench/recorder.py): a block of
standard 8-byte data frames as the lines python-can's ``CanutilsLogWriter`` writes, in
one compiled pass.
"""

from __future__ import annotations

import io
from collections import deque
from pathlib import Path
from typing import IO

import numpy as np
from numba import njit

CHUNK_BYTES = 1 << 20  # the bytes read at a time (about 24 000 lines)
Frames = tuple[np.ndarray, np.ndarray, np.ndarray]  # ids, extended, (n, 8) data

_MIN_BODY = 26  # "(0) c iii#" and 16 data digits


@njit(cache=True, nogil=True)
def _hex(c):
    """The value of an ASCII hex digit, -1 for any other byte."""
    if 48 <= c <= 57:
        return c - 48
    c |= 0x20
    if 97 <= c <= 102:
        return c - 87
    return -1


@njit(cache=True, nogil=True)
def _frame_line(buf, s, e, ids, data, k):
    """Whether buf[s:e] is a standard 8-byte data frame in the recorder's layout,
    ``(time) channel iii#dddddddddddddddd`` and maybe `` R`` or `` T``; if so its id
    and data go to row k. The time and channel: their shape only."""
    end = e
    if e - s >= 2 and buf[e - 2] == 32:
        d = buf[e - 1] | 0x20
        if d == 114 or d == 116:  # r, t
            end = e - 2
    if end - s < _MIN_BODY or buf[s] != 40 or buf[end - 21] != 32 or buf[end - 17] != 35:
        return False
    space = s + 1
    while space < end - 21 and buf[space] != 32:
        space += 1
    if space <= s + 2 or space >= end - 22 or buf[space - 1] != 41:
        return False
    ident = 0
    for j in range(end - 20, end - 17):
        v = _hex(np.int64(buf[j]))
        if v < 0:
            return False
        ident = ident * 16 + v
    for b in range(8):
        hi, lo = _hex(np.int64(buf[end - 16 + 2 * b])), _hex(np.int64(buf[end - 15 + 2 * b]))
        if hi < 0 or lo < 0:
            return False
        data[k, b] = hi * 16 + lo
    ids[k] = ident
    return True


@njit(cache=True, nogil=True)
def _scan(buf, starts, ends, ok, ids, data):
    """Split buf into lines (at each newline; the last may lack it) and read each line's frame
    where the fast path can (``_frame_line``), never a line with a carriage return (a
    line break too, to python-can); returns the number of lines."""
    n = buf.shape[0]
    line = 0
    i = 0
    while i < n:
        s = i
        cr = False
        while i < n and buf[i] != 10:
            cr |= buf[i] == 13
            i += 1
        starts[line], ends[line] = s, i
        ok[line] = not cr and _frame_line(buf, s, i, ids, data, line)
        line += 1
        i += 1
    return line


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

    a = np.frombuffer(chunk, np.uint8)
    cap = int(np.count_nonzero(a == 0x0A)) + 1
    starts, ends = np.empty(cap, np.int64), np.empty(cap, np.int64)
    ok, ids, data = np.empty(cap, bool), np.full(cap, -1, np.int64), np.zeros((cap, 8), np.uint8)
    m = _scan(a, starts, ends, ok, ids, data)
    starts, ends, ok, ids, data = starts[:m], ends[:m], ok[:m], ids[:m], data[:m]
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


# -- writing: the recorder's lines of a block of standard 8-byte data frames ----------
_EXACT_BELOW_S = 2.0**53 / 1e6  # t x 1e6 is an integer-exact double below this
_HEX_DIGITS = np.frombuffer(b"0123456789ABCDEF", np.uint8)


def microseconds(stamps: np.ndarray) -> np.ndarray | None:
    """rint(t x 1e6) of each time stamp, the microseconds ``f"{t:f}"`` writes; None if
    one is negative (-0.0 too), huge, or its product lies within rounding error of a
    half microsecond, where only Python's correctly rounded formatting is sure. The
    product is within half a spacing of t x 10^6, so one farther than that from a half
    microsecond rounds as the exact value does."""
    t = np.asarray(stamps, np.float64)
    scaled = t * 1e6  # correctly rounded: within half a spacing of the true product
    fraction = scaled - np.floor(scaled)  # exact below 2^53
    if not (~np.signbit(t) & (t < _EXACT_BELOW_S)
            & (np.abs(fraction - 0.5) > 0.5 * np.spacing(scaled))).all():
        return None
    return np.rint(scaled).astype(np.int64)


@njit(cache=True, nogil=True)
def _put_digits(out, o, value, width):
    """``value`` (>= 0) in decimal at out[o:], at least ``width`` digits; the new end."""
    n = 1
    v = value // 10
    while v:
        n += 1
        v //= 10
    n = max(n, width)
    for k in range(n):
        out[o + n - 1 - k] = 48 + value % 10
        value //= 10
    return o + n


@njit(cache=True, nogil=True)
def _lines(ids, data, stamps, micro, name, tail, hexd, out):
    """The candump lines of n frames into ``out``; returns the bytes written. A line's
    ``(time) name `` head is made where the time changes (0.0 always: -0.0 reads apart
    but compares equal), else copied from the line before."""
    o = 0
    head, head_len = 0, 0
    for k in range(ids.shape[0]):
        if k == 0 or stamps[k] != stamps[k - 1] or stamps[k] == 0.0:
            head = o
            out[o] = 40  # (
            o = _put_digits(out, o + 1, micro[k] // 1_000_000, 1)
            out[o] = 46  # .
            o = _put_digits(out, o + 1, micro[k] % 1_000_000, 6)
            out[o], out[o + 1] = 41, 32  # ") "
            o += 2
            for c in name:
                out[o] = c
                o += 1
            out[o] = 32
            o += 1
            head_len = o - head
        else:
            out[o:o + head_len] = out[head:head + head_len]
            o += head_len
        i = ids[k]
        out[o], out[o + 1], out[o + 2] = hexd[(i >> 8) & 15], hexd[(i >> 4) & 15], hexd[i & 15]
        out[o + 3] = 35  # #
        o += 4
        for b in range(8):
            out[o], out[o + 1] = hexd[data[k, b] >> 4], hexd[data[k, b] & 15]
            o += 2
        for c in tail:
            out[o] = c
            o += 1
    return o


def format_lines(ids: np.ndarray, data: np.ndarray, stamps: np.ndarray, name: str,
                 is_rx: bool) -> bytes | None:
    """``(time) name iii#dddddddddddddddd R|T`` per frame, as python-can's
    ``CanutilsLogWriter`` writes a standard 8-byte data frame, in one compiled pass;
    None when a time stamp needs Python's formatting (``microseconds``)."""
    micro = microseconds(stamps)
    if micro is None:
        return None
    name_bytes = np.frombuffer(name.encode("ascii"), np.uint8)
    tail = np.frombuffer(b" R\n" if is_rx else b" T\n", np.uint8)
    n = ids.shape[0]
    out = np.empty(n * (44 + name_bytes.shape[0]), np.uint8)  # 20 time digits at most
    used = _lines(np.ascontiguousarray(ids, np.int64), np.ascontiguousarray(data, np.uint8),
                  np.ascontiguousarray(stamps, np.float64), micro, name_bytes, tail,
                  _HEX_DIGITS, out)
    return out[:used].tobytes()


def load_formatter() -> None:
    """Load (or compile) ``format_lines``'s compiled pass, before a run's devices open."""
    format_lines(np.zeros(1, np.int64), np.zeros((1, 8), np.uint8), np.zeros(1), "imu", True)
