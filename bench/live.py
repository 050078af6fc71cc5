"""Live monitoring in Rerun: what a technician watches during a procedure.

Every run writes ``recording.rrd`` in its output directory; optionally the same data
goes to a viewer (``live``: spawn one, ``connect``: to a running one, ``serve``: a
loopback-only gRPC server plus web viewer). The view is fenced off from the procedure:
``log_*`` calls only append to in-memory buffers (the IMU's raw arrays by reference,
scalars to lists), a flush a few times a second (wall clock) turns them into prepared
columns, block means of the IMU included, and a worker thread per sink sends them with
``send_columns``; a viewer sink that fails or lags is logged once and dropped. The file
sink is never dropped. A file-only view made ``deferred`` opens its recording on a
thread once ``begin`` is called (Rerun's import, about half a second, then overlaps the
run's first seconds); until then rows wait in the buffers. One made ``held`` (a lockstep
simulation's, which runs as fast as its host can) keeps its rows, reduced at each
flush, and writes them in one go once the run is over: from ``write_aside`` on in a
forked child, while the report is drawn (else at ``close``), so neither Rerun's import
nor its encoding threads compete with the run for the cores.

Entity paths (stable; listed in the README):

- ``imu/gyro_deg_s/{x,y,z}``, ``imu/accel_mps2/{x,y,z}``: decimated block means.
- ``table/{inner,outer}/angle_deg/{demand,actual}``, ``table/{inner,outer}/rate_deg_s/actual``.
- ``world/imu``: the IMU attitude (Transform3D + box) in an N-U-E world (``world``).
- ``estimates/<group>/<state>/{value,upper,lower}``: filter states with +-3 sigma.
- ``nav/velocity_error_mps/{north,up,east}``, ``nav/position_error_m``.
- ``health/{frames,crc_errors,lost_samples,resyncs,invalid_samples,duplicates}``.
- ``events``: phases, moves, faults and stops as a text log.
- ``result/<group>/...``: the run's final figures (as in result.json), at its end.

Timelines: ``imu_time`` (a duration, from IMU time) and ``wall_time`` (a timestamp).
"""

from __future__ import annotations

import logging
import pickle
import subprocess
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from bench.live_sinks import (
    AXIS_NAMES,
    NUE_NAMES,
    Column,
    ImuBlockMeans,
    SinkWorker,
    default_blueprint,
    finish_writer,
    fork_writer,
    free_port,
    reachable,
    read_to_end,
    start_server,
    static_rows,
    stop_group,
)

log = logging.getLogger("bench.live")

SINKS = ("none", "live", "connect", "serve")
FLUSH_PERIOD_S = 0.25  # wall seconds between flushes with a viewer attached
FILE_FLUSH_PERIOD_S = 1.0  # the same for the recording alone (nobody is watching)
ASIDE_TIMEOUT_S = 60.0  # a held recording's writer: at most this long to finish the file
GYRO_PATHS = tuple(f"imu/gyro_deg_s/{n}" for n in AXIS_NAMES)
ACCEL_PATHS = tuple(f"imu/accel_mps2/{n}" for n in AXIS_NAMES)
NAV_PATHS = (*(f"nav/velocity_error_mps/{n}" for n in NUE_NAMES), "nav/position_error_m")
HEALTH_KEYS = ("frames", "crc_errors", "lost_samples", "resyncs", "invalid_samples",
               "duplicates")
HEALTH_PATHS = tuple(f"health/{k}" for k in HEALTH_KEYS)


class LiveView:
    """Fenced Rerun logging for one run: always a file, optionally a viewer."""

    def __init__(self, out_dir: str | Path | None, sink: str = "none", url: str | None = None,
                 imu_rate_hz: float = 20.0, application_id: str = "rins-bench",
                 recording_name: str | None = None, deferred: bool = False,
                 held: bool = False) -> None:
        if sink not in SINKS:
            raise ValueError(f"live sink {sink!r} is not one of {SINKS}")
        if held and sink != "none":
            raise ValueError(f"a held recording has no viewer (live sink {sink!r})")
        self._held = held
        self._aside: tuple[int, int] | None = None  # a held recording's writer: pid, pipe
        self._aside_failed = False
        self.imu_rate_hz = float(imu_rate_hz)
        self.viewer_url: str | None = None
        self._workers: list[SinkWorker] = []
        self._columns: dict[str, Column] = defaultdict(Column)
        # rows of several entities at one time each: paths -> [(t, wall, *values)]
        self._rows: dict[tuple[str, ...], list[tuple[float, ...]]] = defaultdict(list)
        self._estimate_paths: dict[tuple[str, tuple[str, ...]], tuple[str, ...]] = {}
        self._logs: list = []
        self._attitudes: list[tuple[float, ...]] = []  # (t, wall, x, y, z, w)
        self._last_flush = time.monotonic()
        self._flush_period_s = FILE_FLUSH_PERIOD_S
        self._imu_raw: list[tuple] = []  # (index, dtheta, dv, rate_hz, wall) per batch
        self._imu_means = ImuBlockMeans(self.imu_rate_hz)
        self._server: subprocess.Popen | None = None
        self._closed = False
        self.rrd_path = Path(out_dir) / "recording.rrd" if out_dir is not None else None
        self._open_args = (sink, url, application_id, recording_name)
        self._opened = threading.Event()  # set once the sinks are there (or failed)
        self._opener: threading.Thread | None = None
        if not ((deferred or held) and sink == "none"):  # a viewer is up before the run
            self._open_now()

    # -- set-up -----------------------------------------------------------------------
    def begin(self) -> None:
        """Open a deferred recording on a thread of its own. Called once this process
        forks no more (the simulated devices' process is up): a fork while the thread
        imports could leave the child an import lock nobody holds."""
        if self._opened.is_set() or self._opener is not None or self._held:
            return
        self._opener = threading.Thread(target=self._open_now, name="rerun-open",
                                        daemon=True)
        self._opener.start()

    def write_aside(self) -> None:
        """A held recording goes to a child process from now on (the run is over; this
        one writes the report meanwhile): forked with the rows kept so far, it takes the
        rest at ``close``. Kept in this process when it cannot fork safely."""
        if not self._held or self._aside is not None or self._closed:
            return
        self._reduce()
        self._aside = fork_writer(self._write_aside)
        if self._aside is not None:  # the child has them
            self._clear()

    def _write_aside(self, read_fd: int) -> int:
        """The child's part: open the recording, send the rows kept, then the rest."""
        self._held = False
        self._open_now()
        self.flush()
        rest = read_to_end(read_fd)
        if rest:
            batch = pickle.loads(rest)
            for w in self._workers:
                w.submit(batch)
        for w in self._workers:
            w.close(ASIDE_TIMEOUT_S)
        return 0 if self._workers and all(w.alive for w in self._workers) else 1

    def wait_open(self) -> None:
        """Return once a deferred recording is open (or failed to), in short waits so a
        signal's handler runs meanwhile."""
        while self._opener is not None and self._opener.is_alive():
            self._opener.join(0.05)

    def _open_now(self) -> None:
        try:
            self._open(*self._open_args)
        except Exception as exc:  # noqa: BLE001 - a viewer problem never stops a run
            log.warning("rerun live view unavailable: %s", exc)
        finally:
            self._opened.set()

    def _open(self, sink: str, url: str | None, app: str, name: str | None) -> None:
        import rerun as rr

        blueprint = default_blueprint()
        statics = static_rows()
        if self.rrd_path is not None:
            self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            rec = rr.RecordingStream(app)
            rec.set_sinks(rr.FileSink(str(self.rrd_path)), default_blueprint=blueprint)
            if name:
                rec.send_recording_name(name)
            self._workers.append(SinkWorker("file", rec, bounded=False))
        if sink == "none":
            url = None
        else:
            if sink == "serve":
                url = self._start_server()
            elif sink == "live":
                url = self._spawn_viewer()
            url = url or "rerun+http://127.0.0.1:9876/proxy"
            if not reachable(url):
                log.warning("no Rerun viewer answers at %s: live view off, "
                            "recording.rrd is still written", url)
                url = None
        if url is not None:
            view = rr.RecordingStream(app)
            view.set_sinks(rr.GrpcSink(url), default_blueprint=blueprint)
            self._workers.append(SinkWorker("viewer", view, bounded=True))
            self.viewer_url = url
            self._flush_period_s = FLUSH_PERIOD_S
        for w in self._workers:
            w.submit(statics)

    def _start_server(self) -> str:
        """A loopback-only gRPC server and web viewer (live_sinks.start_server)."""
        self._server, url, self.web_url = start_server()
        print(f"rerun: web viewer at {self.web_url} (gRPC {url})", flush=True)
        return url

    def _spawn_viewer(self) -> str:
        import rerun as rr

        port = free_port()
        rr.spawn(port=port, connect=False)
        return f"rerun+http://127.0.0.1:{port}/proxy"

    # -- logging (cheap; called from the procedure thread) -----------------------------
    def _add(self, path: str, t_s: float | np.ndarray, values: float | np.ndarray) -> None:
        """Buffer rows of one scalar entity (times and values, scalars or 1-D arrays)."""
        self._columns[path].add(t_s, values, time.time())

    def _add_row(self, paths: tuple[str, ...], t_s: float, values) -> None:
        """Buffer one row of several scalar entities at one time: a tuple, split into
        their columns at the flush."""
        self._rows[paths].append((t_s, time.time(), *values))

    def log_imu(self, batch) -> None:
        """Decimated block means of rate (deg/s) and specific force (m/s^2); the batch's
        arrays are kept by reference and reduced at the next flush."""
        if self._closed or len(batch) == 0:
            return
        self._imu_raw.append((batch.index, batch.dtheta_rad, batch.dv_mps,
                              float(batch.rate_hz), time.time()))
        self._maybe_flush()

    def _imu_columns(self) -> None:
        """The buffered IMU batches as block means, into their columns."""
        raw, self._imu_raw = self._imu_raw, []
        for tb, wb, gyro, accel in self._imu_means.reduce(raw):
            for k in range(3):
                self._columns[GYRO_PATHS[k]].add_rows(tb, gyro[:, k], wb)
                self._columns[ACCEL_PATHS[k]].add_rows(tb, accel[:, k], wb)

    def log_table(self, t_s: float, axis: int | str, demand_deg: float | None,
                  actual_deg: float | None, rate_deg_s: float | None = None) -> None:
        name = {1: "inner", 2: "outer"}.get(int(axis), str(axis)) if not isinstance(
            axis, str) else axis
        if demand_deg is not None:
            self._add(f"table/{name}/angle_deg/demand", t_s, demand_deg)
        if actual_deg is not None:
            self._add(f"table/{name}/angle_deg/actual", t_s, actual_deg)
        if rate_deg_s is not None:
            self._add(f"table/{name}/rate_deg_s/actual", t_s, rate_deg_s)
        self._maybe_flush()

    def log_estimates(self, t_s: float, group: str, names, values, sigmas) -> None:
        """States of one group with +-3 sigma bands, e.g. group 'accel_bias_ug'."""
        key = (group, tuple(names))
        paths = self._estimate_paths.get(key)
        if paths is None:
            paths = self._estimate_paths[key] = tuple(
                f"estimates/{group}/{n}/{band}" for n in key[1]
                for band in ("value", "upper", "lower"))
        v, sig = np.asarray(values, dtype=float), np.asarray(sigmas, dtype=float)
        k = min(len(key[1]), v.size, sig.size)  # as zip would pair them
        bands = np.column_stack([v[:k], v[:k] + 3.0 * sig[:k], v[:k] - 3.0 * sig[:k]])
        self._add_row(paths[:3 * k], float(t_s), bands.ravel().tolist())
        self._maybe_flush()

    def log_attitude(self, t_s: float, c_rn: np.ndarray) -> None:
        """The IMU's attitude (body to N-U-E) at one time; buffered, sent as columns."""
        if self._closed:
            return
        from bench.nav.attitude import dcm_to_quat

        q = dcm_to_quat(np.asarray(c_rn))  # scalar first; Rerun wants xyzw
        self._attitudes.append((float(t_s), time.time(), q[1], q[2], q[3], q[0]))
        self._maybe_flush()

    def log_nav_error(self, t_s: float, vel_err_n: np.ndarray, pos_err_m: float) -> None:
        """North, up, east velocity errors (m/s) and the position error (m) at one time."""
        north, up, east = np.asarray(vel_err_n, dtype=float).tolist()[:3]
        self._add_row(NAV_PATHS, float(t_s), [north, up, east, float(pos_err_m)])
        self._maybe_flush()

    def log_health(self, t_s: float, health) -> None:
        self._add_row(HEALTH_PATHS, t_s, [float(getattr(health, k)) for k in HEALTH_KEYS])
        self._maybe_flush()

    def log_event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """One line of the run's event log; the sinks make its Rerun TextLog, so the
        procedure thread never waits for Rerun's import (a deferred view's, on its
        thread)."""
        if self._closed:
            return
        self._logs.append(("text", "events", (float(t_s), time.time(), text, level)))
        self._maybe_flush(force=level in ("WARN", "ERROR"))

    def log_result(self, result: dict) -> None:
        """The run's final figures (result.json's numeric leaves of the calibration,
        alignment and navigation groups) as ``result/<group>/...`` scalars at the end."""
        t = float(result.get("duration_s") or 0.0)

        def leaves(prefix: str, node: object) -> None:
            if isinstance(node, dict):
                for key, value in node.items():
                    leaves(f"{prefix}/{key}", value)
            elif isinstance(node, (int, float)) and not isinstance(node, bool):
                self._add(prefix, t, float(node))

        for group in ("calibration", "alignment", "navigation"):
            if isinstance(result.get(group), dict):
                node = {k: v for k, v in result[group].items() if k != "velocity_error_history"}
                leaves(f"result/{group}", node)
        self.log_event(t, f"{result.get('procedure')} {result.get('status')}"
                       + (f": {result['reason']}" if result.get("reason") else ""),
                       "INFO" if result.get("status") == "completed" else "ERROR")

    # -- batching -----------------------------------------------------------------------
    def _maybe_flush(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_flush >= self._flush_period_s:
            self.flush()

    def flush(self) -> None:
        """Hand the buffered rows to the sinks as send_columns batches (kept while a
        deferred recording is still opening; reduced and kept by a held one)."""
        if not self._opened.is_set():
            if self._held:
                self._last_flush = time.monotonic()
                self._reduce()
            return
        if not self._workers:
            self._clear()
            return
        self._last_flush = time.monotonic()
        self._reduce()
        batch = self._take_batch()
        if batch:
            for w in self._workers:
                w.submit(batch)

    def _take_batch(self) -> list:
        """Every reduced row as one batch for the sinks, emptying the buffers."""
        batch: list = []
        for path, col in self._columns.items():
            rows = col.take()
            if rows is not None:
                t, v, wall = rows
                batch.append(("columns", path, (t, wall, v)))
        if self._attitudes:
            table = np.array(self._attitudes, dtype=float)
            self._attitudes = []
            batch.append(("transforms", "world/imu", (table[:, 0], table[:, 1], table[:, 2:])))
        batch.extend(self._logs)
        self._logs = []
        return batch

    def _clear(self) -> None:
        """Drop every buffered row (no sink takes them here)."""
        self._columns.clear()
        self._rows.clear()
        self._logs.clear()
        self._attitudes.clear()
        self._imu_raw.clear()

    def _reduce(self) -> None:
        """The IMU batches to block means, and rows of several entities to their
        columns."""
        if self._imu_raw:
            self._imu_columns()
        grouped, self._rows = self._rows, defaultdict(list)
        for paths, group in grouped.items():
            table = np.array(group, dtype=float)
            for i, path in enumerate(paths):
                self._columns[path].add_rows(table[:, 0], table[:, 2 + i], table[:, 1])

    def close(self, timeout_s: float = 5.0) -> None:
        """Flush everything; the file sink is drained, a stuck viewer is abandoned."""
        if self._closed:
            return
        if self._aside is not None:
            self._close_aside()
            return
        self.wait_open()
        if not self._opened.is_set():  # held, or deferred and never begun
            self._open_now()
        try:
            self.flush()
        except Exception as exc:  # noqa: BLE001
            log.warning("rerun flush at close failed: %s", exc)
        self._closed = True
        for w in self._workers:
            w.close(timeout_s if w.name == "file" else min(timeout_s, 2.0))
        if self._server is not None:
            stop_group(self._server)

    def _close_aside(self) -> None:
        """The rows since the fork to the writer, then wait for it to finish the file."""
        assert self._aside is not None
        (pid, write_fd), self._aside = self._aside, None
        self._closed = True
        self._reduce()
        code = finish_writer(pid, write_fd, pickle.dumps(self._take_batch(), protocol=5),
                             ASIDE_TIMEOUT_S)
        if code != 0:
            self._aside_failed = True
            log.warning("rerun file sink dropped: its writer %s", "did not finish within "
                        f"{ASIDE_TIMEOUT_S:g} s" if code is None else f"ended with exit {code}")

    @property
    def dropped(self) -> list[str]:
        return [w.name for w in self._workers if not w.alive] + \
            (["file"] if self._aside_failed else [])
