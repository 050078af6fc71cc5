"""The parts of the live view (``bench.live.LiveView``): one Rerun stream per sink fed by
its own thread, the viewer and server processes it may start, the column buffers a flush
empties, and the technician's blueprint."""

from __future__ import annotations

import logging
import os
import queue
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from bench.signals import HANDLED  # the parent's to act on, not the writer's

log = logging.getLogger("bench.live")

VIEWER_QUEUE_BATCHES = 64
AXIS_NAMES = ("x", "y", "z")
NUE_NAMES = ("north", "up", "east")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_group(proc: subprocess.Popen) -> None:
    """Terminate a server started in its own session, children included."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=2.0)
            return
        except subprocess.TimeoutExpired:
            continue


# a Rerun viewer's gRPC address: rerun+http://HOST:PORT/proxy (or rerun://, http(s)://)
VIEWER_URL = re.compile(r"^(rerun(\+https?)?|https?)://([^/:\s]+):(\d{1,5})(/\S*)?$")


def viewer_address(url: str) -> tuple[str, int] | None:
    """(host, port) of a viewer URL, or None when ``url`` cannot be one."""
    m = VIEWER_URL.match(url)
    if not m or not 1 <= int(m.group(4)) <= 65535:
        return None
    return m.group(3), int(m.group(4))


def reachable(url: str, timeout_s: float = 0.5) -> bool:
    """True when something accepts TCP connections at the viewer URL's host and port."""
    address = viewer_address(url)
    if address is None:
        return False
    try:
        socket.create_connection(address, timeout=timeout_s).close()
        return True
    except OSError:
        return False


def start_server() -> tuple[subprocess.Popen, str, str]:
    """A loopback-only gRPC server and web viewer (the ``rerun`` binary, --bind), in a
    session of its own (its wrapper script spawns the viewer): (process, gRPC URL, web
    viewer URL), once the gRPC port accepts connections or after 10 s."""
    import shutil
    from pathlib import Path

    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    grpc_port, web_port = free_port(), free_port()
    server = subprocess.Popen(
        [exe, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
         "--web-viewer-port", str(web_port)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", grpc_port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.1)
    return server, url, f"http://127.0.0.1:{web_port}/?url={url}"


def fork_writer(write: Callable[[int], int]) -> tuple[int, int] | None:
    """Fork a child that runs ``write(read_fd)`` and leaves with its return code, deaf
    to the signals its parent acts on (the parent's exits, handlers and buffered output
    stay the parent's): (pid, the pipe's write end). None when this process must not
    fork: other threads run (a lock one holds would stay held in the child), Rerun's
    runtime among them once it is imported."""
    if threading.active_count() > 1 or "rerun_bindings" in sys.modules:
        return None
    read_fd, write_fd = os.pipe()
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, HANDLED)
    try:
        pid = os.fork()
    except OSError:
        os.close(read_fd)
        os.close(write_fd)
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        return None
    if pid == 0:
        code = 1
        try:
            os.close(write_fd)
            signal.set_wakeup_fd(-1)
            for sig in HANDLED:
                signal.signal(sig, signal.SIG_IGN)
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
            code = write(read_fd)
        except BaseException as exc:  # noqa: BLE001 - said, then the child's exit code
            print(f"bench: recording writer failed: {exc}", file=sys.stderr, flush=True)
        finally:
            os._exit(code)
    signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    os.close(read_fd)
    return pid, write_fd


def read_to_end(fd: int) -> bytes:
    """Everything written to the pipe ``fd`` until its writer closed it."""
    parts = []
    while chunk := os.read(fd, 1 << 20):
        parts.append(chunk)
    os.close(fd)
    return b"".join(parts)


def finish_writer(pid: int, write_fd: int, data: bytes, timeout_s: float) -> int | None:
    """Send the child its last ``data``, close the pipe and wait for it: its exit code,
    or None once it was killed, ``timeout_s`` after the call (a child that reads
    nothing blocks neither the send nor the wait beyond that)."""
    deadline = time.monotonic() + timeout_s
    left = memoryview(data)
    os.set_blocking(write_fd, False)
    try:
        while left and time.monotonic() < deadline:
            if select.select([], [write_fd], [], 0.1)[1]:
                try:
                    left = left[os.write(write_fd, left):]
                except BlockingIOError:
                    continue
                except OSError:  # the child is gone: its exit code says how
                    break
    finally:
        os.close(write_fd)
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return None
        time.sleep(0.01)


def static_rows() -> list:
    """The recording's static entities: the world's axes, the IMU box and its axes,
    the IMU and navigation series' names."""
    import rerun as rr

    out = [("static", "world", rr.ViewCoordinates.FUR),
           ("static", "world/imu/box", rr.Boxes3D(half_sizes=[[0.5, 0.2, 0.3]],
                                                  colors=[[90, 160, 230]],
                                                  labels=["IMU"])),
           ("static", "world/imu/axes", rr.Arrows3D(
               vectors=[[0.9, 0, 0], [0, 0.6, 0], [0, 0, 0.7]],
               colors=[[230, 60, 60], [60, 200, 60], [60, 90, 230]],
               labels=["x fwd", "y up", "z right"]))]
    for group, names in (("imu/gyro_deg_s", AXIS_NAMES), ("imu/accel_mps2", AXIS_NAMES),
                         ("nav/velocity_error_mps", NUE_NAMES)):
        for n in names:
            out.append(("static", f"{group}/{n}", rr.SeriesLines(names=[n])))
    return out


def default_blueprint():
    """The technician's layout: health, table, attitude, calibration, alignment, nav."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="health", name="Data health"),
                rrb.TimeSeriesView(origin="table/inner", name="Inner axis (azimuth)"),
                rrb.TimeSeriesView(origin="table/outer", name="Outer axis"),
                rrb.Spatial3DView(origin="world", name="IMU attitude (N-U-E)"),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="estimates/accel_bias_ug", name="Accel bias, ug"),
                rrb.TimeSeriesView(origin="estimates/gyro_scale_factor_ppm",
                                   name="Gyro scale factor, ppm"),
                rrb.TimeSeriesView(origin="estimates/gyro_misalignment_arcsec",
                                   name="Gyro misalignment, arcsec"),
                rrb.TimeSeriesView(origin="estimates/attitude_error_arcsec",
                                   name="Attitude error (n, u, e), arcsec"),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="nav", name="Navigation errors"),
                rrb.TimeSeriesView(origin="imu/gyro_deg_s", name="Gyro rate, deg/s"),
                rrb.TimeSeriesView(origin="imu/accel_mps2", name="Specific force, m/s^2"),
                rrb.TextLogView(origin="events", name="Events"),
            ),
        ),
        rrb.TimePanel(timeline="imu_time", state="collapsed"),
        collapse_panels=True,
    )


class SinkWorker:
    """One Rerun recording stream fed from a queue by its own thread."""

    def __init__(self, name: str, rec, bounded: bool) -> None:
        self.name = name
        self.rec = rec
        self.queue: queue.Queue = queue.Queue(maxsize=VIEWER_QUEUE_BATCHES if bounded else 0)
        self.alive = True
        self.thread = threading.Thread(target=self._run, name=f"rerun-{name}", daemon=True)
        self.thread.start()

    def submit(self, batch: list) -> None:
        if not self.alive:
            return
        try:
            self.queue.put_nowait(batch)
        except queue.Full:
            self.drop("lagging (queue full)")

    def drop(self, why: str) -> None:
        if self.alive:
            self.alive = False
            log.warning("rerun %s sink dropped: %s; the procedure goes on", self.name, why)

    def _run(self) -> None:
        import rerun as rr

        while True:
            batch = self.queue.get()
            if batch is None:
                return
            if not self.alive:
                continue
            try:
                for kind, path, payload in batch:
                    if kind in ("columns", "transforms"):  # (times, wall times, values)
                        times, wall, values = payload
                        indexes = [rr.TimeColumn("imu_time", duration=times)]
                        if wall is not None:
                            indexes.append(rr.TimeColumn("wall_time", timestamp=wall))
                        columns = rr.Scalars.columns(scalars=values) if kind == "columns" \
                            else rr.Transform3D.columns(quaternion=values)  # (n, 4) xyzw
                        self.rec.send_columns(path, indexes=indexes, columns=columns)
                    elif kind == "static":
                        self.rec.log(path, payload, static=True)
                    else:  # "text": (t, wall, text, level), a line of the event log
                        t, wall, text, level = payload
                        self.rec.set_time("imu_time", duration=t)
                        self.rec.set_time("wall_time", timestamp=wall)
                        self.rec.log(path, rr.TextLog(text, level=level))
            except Exception as exc:  # noqa: BLE001 - fenced: never reaches the procedure
                self.drop(f"{type(exc).__name__}: {exc}")

    def close(self, timeout_s: float) -> None:
        try:
            self.queue.put(None, timeout=timeout_s)
        except queue.Full:
            self.drop("did not drain at close")
            return
        self.thread.join(timeout_s)
        if self.thread.is_alive():
            self.drop("did not drain at close")
            return
        try:
            self.rec.flush(timeout_sec=timeout_s)
            self.rec.disconnect()  # finalises the .rrd (footer) or closes the gRPC link
        except Exception as exc:  # noqa: BLE001
            self.drop(f"flush failed: {exc}")


_SCALARS = (float, int, np.floating, np.integer)  # np.float64 is a float; others not


class Column:
    """Buffered rows of one scalar entity: scalars in lists, arrays as chunks, in order."""

    __slots__ = ("t", "v", "w", "chunks")

    def __init__(self) -> None:
        self.t: list[float] = []
        self.v: list[float] = []
        self.w: list[float] = []
        self.chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def add(self, t_s: float | np.ndarray, value: float | np.ndarray, wall: float) -> None:
        if isinstance(t_s, _SCALARS) and isinstance(value, _SCALARS) \
                or np.ndim(t_s) == 0 and np.ndim(value) == 0:
            self.t.append(float(t_s))
            self.v.append(float(value))
            self.w.append(wall)
            return
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        v = np.atleast_1d(np.asarray(value, dtype=float))
        self.add_rows(t, v, np.full(t.shape, wall))

    def add_rows(self, t: np.ndarray, v: np.ndarray, wall: np.ndarray) -> None:
        self._scalars_to_chunk()
        self.chunks.append((t, v, wall))

    def _scalars_to_chunk(self) -> None:
        if self.t:
            self.chunks.append((np.array(self.t), np.array(self.v), np.array(self.w)))
            self.t, self.v, self.w = [], [], []

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(times, values, wall times) of every buffered row, emptying the buffer."""
        self._scalars_to_chunk()
        if not self.chunks:
            return None
        chunks, self.chunks = self.chunks, []
        if len(chunks) == 1:
            return chunks[0]
        return tuple(np.concatenate(x) for x in zip(*chunks))  # type: ignore[return-value]


IMU_GROUP_BATCHES = 32  # IMU batches reduced to block means together (about 20 k samples)


def _block_sums(x: np.ndarray, n_block: int) -> np.ndarray:
    """Sums of consecutive blocks of ``n_block`` rows of ``x`` (m, k), in order: a
    slice added at a time (numpy's sum over the middle axis of (m / n, n, 3) is
    several times slower, with the same sums)."""
    blocks = x.reshape(-1, n_block, x.shape[1])
    out = blocks[:, 0].copy()
    for i in range(1, n_block):
        out += blocks[:, i]
    return out


class ImuBlockMeans:
    """IMU batches as block means of rate (deg/s) and specific force (m/s^2),
    ``rate_hz`` rows a second, a group of batches at a time (copies that stay in the
    cache, not one of all the samples at once); the samples of an unfinished block wait
    for the next group or call. Times and wall times are taken at the block ends only."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = float(rate_hz)
        self._residue: list[tuple] = []  # the unfinished block's part of each batch

    def reduce(self, raw: list[tuple]) -> list[tuple[np.ndarray, ...]]:
        """(times, wall times, gyro (m, 3), accel (m, 3)) per group of ``raw`` batches,
        each (index, dtheta, dv, rate_hz, wall)."""
        out = []
        for k in range(0, len(raw), IMU_GROUP_BATCHES):
            means = self._group(raw[k:k + IMU_GROUP_BATCHES])
            if means is not None:
                out.append(means)
        return out

    def _group(self, group: list[tuple]) -> tuple[np.ndarray, ...] | None:
        entries = [*self._residue, *group]
        rate = entries[-1][3]
        n_block = max(1, int(round(rate / self.rate_hz)))
        lengths = np.array([len(e[0]) for e in entries])
        m = (int(lengths.sum()) // n_block) * n_block
        self._residue, start = [], 0
        for e, n in zip(entries, lengths.tolist()):
            if start + n > m:  # the unfinished block's samples, with their batch's wall time
                k = max(m - start, 0)
                self._residue.append((e[0][k:], e[1][k:], e[2][k:], e[3], e[4]))
            start += n
        if m == 0:
            return None
        ends = np.arange(n_block - 1, m, n_block)
        tb = (np.concatenate([e[0] for e in entries])[ends] + 1) / rate
        wb = np.array([e[4] for e in entries])[np.searchsorted(np.cumsum(lengths), ends,
                                                                side="right")]
        dth = np.concatenate([e[1] for e in entries])[:m]
        dv = np.concatenate([e[2] for e in entries])[:m]
        scale = rate / n_block
        return (tb, wb, _block_sums(dth, n_block) * (scale * 180.0 / np.pi),
                _block_sums(dv, n_block) * scale)
