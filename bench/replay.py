"""Replaying a recorded run: its processing re-run from ``raw/`` and ``config.toml`` alone.

The recorded IMU is read through the same decoder as the live run, and the procedure's
chain is fed exactly the samples the runner fed it (those inside the path, and none past
the sample where the run's IMU health check stopped it), so the processing figures are
the same, bit for bit, when nothing changed. The procedure is
named in ``raw/meta.json`` (a recording of an older bench: in result.json).

The status says how the recorded run ended: ``completed`` when the recording covers the
path and the run wrote its result; ``aborted`` when it was stopped (early, or after the
path's end: the recording then complete, and the reason says so), or ended without a
result at all (killed: result.json still says ``running``, or is missing); ``failed``
when the processing cannot compute from what is there, or when the recording holds less
than the run's result says (it ends before the path's end of a completed run, or decodes
with more CRC errors or lost samples than the run counted: exit 4, no figures), and when
the recording passes the run's lost-or-invalid tolerance (the run's own stop: exit 4,
with the run's reason and figures). The recording is checked first, as ``bench export``
checks it (bench/recording.py). Truth
(sim runs) and the start time are carried over from the original result. SIGINT or
SIGTERM end the replay as ``aborted`` with the phase named, exit 3, as they end a run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from bench.errors import EXIT_ABORTED, EXIT_FAULT, EXIT_OK, ConfigError, exit_code_of
from bench.imu_health import beyond_message, first_beyond
from bench.recording import TOL_S, ends_before, incomplete, open_recording, shortfall
from bench.signals import PROCESS, Interrupted
from drivers.imu.base import Imu


@dataclass
class Fed:
    """How far a replay has fed its chain: samples fed, the last IMU time read, the
    samples the runner's health check had counted, and why the check stopped it."""

    samples: int = 0
    t_s: float = 0.0
    delivered: int = 0
    stopped: str | None = None


@dataclass(frozen=True)
class Tolerance:
    """The run's IMU health tolerance (``imu.max_lost_samples``, ``max_lost_fraction``),
    and the name the stop's message gives the IMU."""

    max_lost_samples: int
    max_lost_fraction: float
    label: str


def replay_chain(imu: Imu, chain: Any, duration_s: float, fed: Fed,
                 tolerance: Tolerance) -> Fed:
    """Feed a recorded IMU to a chain as the runner did (samples inside the path only);
    ``fed`` (returned) says how far it got (the batch a fault or a signal stopped
    included). Stop where the runner's health check stopped the run (``tolerance``,
    bench/imu_health.py): at the first sample beyond it, among those the runner handled
    (up to the first at the path's end), with the runner's message in ``fed.stopped``."""
    checking = True
    for batch in imu.batches(timeout_s=0.5):
        times = batch.time_s
        if checking and len(batch):
            end = int(np.searchsorted(times, duration_s - TOL_S, side="left"))
            handled = batch.index[:end + 1]
            beyond = first_beyond(handled, fed.delivered, tolerance.max_lost_samples,
                                  tolerance.max_lost_fraction)
            if beyond is not None:
                j, missing = beyond
                if j:
                    _feed_inside(chain, batch.select(slice(0, j)), times[:j], duration_s,
                                 fed)
                fed.t_s = float(times[j])
                fed.stopped = beyond_message(
                    tolerance.label, missing, int(batch.index[j]) + 1, fed.t_s,
                    tolerance.max_lost_samples, tolerance.max_lost_fraction, imu.health,
                    (int(batch.index[-1]) + 1) / float(imu.rate_hz))
                return fed
            fed.delivered += handled.shape[0]
            checking = end >= len(batch)
        fed.t_s = float(times[-1])
        _feed_inside(chain, batch, times, duration_s, fed)
    return fed


def _feed_inside(chain: Any, batch: Any, times: np.ndarray, duration_s: float,
                 fed: Fed) -> None:
    """Feed the samples of ``batch`` inside the path, and count them."""
    keep = times <= duration_s + TOL_S
    part = batch if keep.all() else batch.select(keep)
    if len(part):
        fed.samples += len(part)
        chain.feed(part)


def check_replay_out(run_dir: FsPath, out_dir: FsPath) -> None:
    """The replay's output: not the recorded run itself, and new or empty (exit 2)."""
    from bench.run_record import check_out_dir

    if out_dir.resolve() == run_dir.resolve():
        raise ConfigError(f"--out {out_dir}: the recorded run's own directory; expected a "
                          f"new or empty directory for the replay")
    check_out_dir(out_dir)


def _status(original: dict, t_s: float, duration_s: float,
            data: FsPath) -> tuple[str, str | None]:
    """How the recorded run ended, from its recording (ending at ``t_s``) and its
    result."""
    before = original.get("status")
    if before in (None, "running"):
        return "aborted", (f"the run ended without a result (killed?) at IMU time "
                           f"{t_s:.3f} s")
    short = incomplete(original, t_s, duration_s, data)
    if short is not None:
        return "failed", short
    if before == "completed":
        return "completed", None
    status = before if before in ("aborted", "failed") else "aborted"
    if t_s >= duration_s - TOL_S:  # stopped while it took in the lead, or reported
        ends = (f"{data}: the recording is complete (to IMU time {t_s:.3f} s, past the "
                f"path's end {duration_s:g} s): the run "
                f"{'failed' if status == 'failed' else 'was stopped'} after the path's end")
    else:
        ends = ends_before(t_s, duration_s, data)
    why = original.get("reason")
    return status, f"{ends} (original: {why})" if why else ends


def _process(imu: Any, chain: Any, duration_s: float, fed: Fed, original: dict,
             data: FsPath, tolerance: Tolerance) -> tuple[str, str | None, int, dict]:
    """Feed the recording and compute: (status, reason, exit code, figures)."""
    from bench.result import imu_group

    fault: BaseException | None = None
    end_s = 0.0
    if imu.recorded:
        with imu:
            try:
                end_s = replay_chain(imu, chain, duration_s, fed, tolerance).t_s
            except Exception as exc:  # noqa: BLE001 - the data's faults only; a bug raises
                if exit_code_of(exc) is None:
                    raise
                fault, end_s = exc, fed.t_s
            if fault is not None or fed.stopped is not None:
                for batch in imu.batches(timeout_s=0.5):  # the health of all of it
                    end_s = float(batch.time_s[-1]) if len(batch) else end_s
    now = imu_group(imu.rate_hz, fed.samples, imu.health)
    status, reason = _status(original, end_s, duration_s, data)
    short = shortfall(original, now, imu.health.resyncs, end_s, duration_s, data)
    if short is not None:
        stopped = f"the processing stopped: {fault}" if fault is not None else None
        return "failed", "; ".join(p for p in (short, stopped) if p), EXIT_FAULT, {}
    if fed.stopped is not None:  # where the run stopped, for the run's reason
        return "failed", fed.stopped, EXIT_FAULT, _partial_result(chain)
    try:
        if fault is not None:
            raise fault
        return status, reason, EXIT_OK, dict(chain.result())
    except Exception as exc:  # noqa: BLE001 - the data's faults only; a bug raises on
        code = exit_code_of(exc)
        if code is None:
            raise
        if original.get("status") in (None, "running"):
            return status, f"{reason}; no figures: {exc}", code, {}
        return "failed", f"{exc} (recording ends at IMU time {fed.t_s:.3f} s)", code, {}


def _partial_result(chain: Any) -> dict:
    """The figures of a chain stopped early, as the runner keeps them; {} if the data
    so far gives none."""
    try:
        return dict(chain.result())
    except Exception as exc:  # noqa: BLE001 - the data's faults only; a bug raises
        if exit_code_of(exc) is None:
            raise
        return {}


def replay(run_dir: FsPath, out_dir: FsPath) -> tuple[int, dict]:
    """Replay ``run_dir`` into ``out_dir``; return (exit code, the new result): 0 when the
    processing gave its figures, else the code of what stopped it (result.json says why).
    Callable in-process, as ``run_session`` is."""
    with PROCESS.guarding():
        return _replay(FsPath(run_dir), FsPath(out_dir))


def _replay(run_dir: FsPath, out_dir: FsPath) -> tuple[int, dict]:
    from bench import pathfile, settings
    from bench.result import build_result, imu_group, write_result
    from bench.run_record import write_atomic
    from bench.run_report import write_run_report, write_tables_only

    check_replay_out(run_dir, out_dir)
    rec = open_recording(run_dir)
    original, procedure, cfg = rec.original, rec.procedure, rec.cfg
    path = rec.module.build_path(cfg)
    chain = rec.module.make_chain(cfg)
    imu = rec.imu()
    data, fed = rec.data, Fed()
    try:
        PROCESS.enter("processing")
        ic = cfg.settings.imu
        tolerance = Tolerance(int(ic.max_lost_samples), float(ic.max_lost_fraction),
                              str(data))
        status, reason, code, processing = _process(imu, chain, path.duration_s, fed,
                                                    original, data, tolerance)
    except Interrupted as exc:
        status, reason, code, processing = "aborted", str(exc), EXIT_ABORTED, {}
    extra = {"replay_of": str(run_dir)}
    if original.get("started_at"):
        extra["started_at"] = original["started_at"]

    def result_of(status: str, reason: str | None) -> dict:
        return build_result(procedure, status, reason, original.get("backend", "hardware"),
                            min(fed.t_s, path.duration_s),
                            imu_group(imu.rate_hz, fed.samples, imu.health), processing,
                            original.get("truth"), extra)

    res = result_of(status, reason)
    with PROCESS.deferred():
        out_dir.mkdir(parents=True, exist_ok=True)
        write_atomic(out_dir / "config.toml", settings.dumps(cfg))
        pathfile.keep_copy(cfg, procedure, out_dir)
    try:
        PROCESS.enter("writing the report")
        if processing and code != EXIT_ABORTED:
            write_run_report(out_dir, res, chain, path)
        else:
            write_tables_only(out_dir, res)
    except Interrupted as exc:  # the figures so far stay; the report is the tables only
        code, res = EXIT_ABORTED, result_of("aborted", str(exc))
        with PROCESS.deferred():
            write_tables_only(out_dir, res)
    PROCESS.settle()  # the record is being made final: a signal is recorded only
    if PROCESS.received is not None and code != EXIT_ABORTED:  # one held meanwhile
        code, res = EXIT_ABORTED, result_of("aborted", f"stopped by {PROCESS.received} "
                                                       f"(phase: {PROCESS.phase_at_signal})")
        write_tables_only(out_dir, res)
    write_result(out_dir, res)  # last: the status of result.json and the exit code agree
    return code, res
