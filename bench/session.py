"""One ``bench run``: resolve the config, check the path, record the start, bring the
hardware up, run, process, and write the terminal record, whatever way the run ends.

Order matters for safety and for the record: the output directory, the config and the
path are checked before anything is written or opened (exit 2, nothing sent); then
``config.toml`` and a ``running`` result.json are written (bench/run_record.py), and only
then are kernels loaded and devices opened. SIGINT/SIGTERM/SIGHUP at any moment (bench/signals.py)
end the run as ``aborted`` with the phase in the reason and exit 3; the exit code and
the status of result.json always agree.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import sys
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

from bench import first_run
from bench.contracts import Chain, Hardware
from bench.errors import EXIT_ABORTED, EXIT_INTERNAL, EXIT_OK, BenchError, ConfigError
from bench.run_report import convergence_history as _convergence_history  # noqa: F401
from bench.signals import PROCESS, Interrupted

if TYPE_CHECKING:
    from bench.outcome import RunOutcome
    from bench.path import Path
    from bench.run_record import RunRecord
    from bench.settings import Config, Settings

# imported in the "loading kernels" phase: the commands that do not run (bench
# procedures, bench table, --help) never load numba
KERNEL_IMPORTS = ("bench.nav._loop", "bench.nav._chain_loop")
KERNEL_MODULES = ("bench/nav/_loop.py", "bench/nav/_chain_loop.py", "drivers/sim/_world_loop.py")


def kernels_uncompiled(root: FsPath | None = None) -> bool:
    """True when numba has cached none of the compiled loops in their ``__pycache__``
    yet (a fresh checkout), so this first run spends its first seconds compiling.
    False when unsure (another ``NUMBA_CACHE_DIR``)."""
    import os

    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    root = root or FsPath(__file__).resolve().parent.parent
    sources = [root / rel for rel in KERNEL_MODULES]
    return all(src.exists() and not any((src.parent / "__pycache__").glob(f"{src.stem}.*.nbi"))
               for src in sources)


def _kernels_aside(sim: bool) -> Any:
    """On a simulated run, the world kernel compiling in a child process (cold numba
    cache) while this one loads the other kernels; None otherwise."""
    if not sim:
        return None
    from drivers.sim.kernels import CompiledAside

    return CompiledAside()


def _load_device_kernels(s: Settings, sim: bool) -> None:
    """The IMU decoder's kernels, and a simulated wire IMU's encoder's (and, over CAN,
    the recorder's line formatter's): loaded (or compiled) before any device opens, not
    on the first bytes of the run."""
    from drivers.imu import load_decoder

    if sim and s.sim.transport == "direct":
        return
    load_decoder(s.imu.protocol)
    if sim:
        from drivers.sim.kernels import load_encoder

        load_encoder(s.imu.protocol)
        if s.imu.protocol == "can-imu":  # the recorder's lines of the block bus's frames
            from drivers.candump_log import load_formatter

            load_formatter()


# the modules the live view and the report import (about 0.4 s): on a first run they are
# imported while the world kernel compiles aside, not after it; Rerun not for a held
# recording, which a child forked at the end imports (Rerun's threads forbid the fork)
IMPORT_AHEAD = ("rerun", "bench.plots")


def _import_ahead(held_recording: bool) -> None:
    for name in IMPORT_AHEAD:
        if not (held_recording and name == "rerun"):
            importlib.import_module(name)


def run_session(procedure: str, out_dir: FsPath, *, config_file: str | None = None,
                sets: list[str] | tuple = (), seed: int | None = None,
                speed: float | None = None, sim: bool = False, live_sink: str = "none",
                live_url: str | None = None, quiet: bool = False,
                result_only: bool = False) -> tuple[int, dict]:
    """Run ``procedure``; return (exit code, result dict). Writes out_dir/result.json.

    ``result_only``: the directory is not kept (a campaign case's), so the run writes
    no Rerun recording and a report.md of tables without figures, and a direct run reads
    at least ``RESULT_ONLY_READ_S`` (bench/settings/sections.py) at a time; the result
    is the same.

    Callable in-process: on a thread other than the main one no signal handler is
    installed (the runner's window installs none there either)."""
    with PROCESS.guarding():
        return _session(procedure, FsPath(out_dir), config_file, list(sets), seed, speed,
                        sim, live_sink, live_url, quiet, result_only)


def _session(procedure: str, out_dir: FsPath, config_file: str | None, sets: list[str],
             seed: int | None, speed: float | None, sim: bool, live_sink: str,
             live_url: str | None, quiet: bool, result_only: bool) -> tuple[int, dict]:
    from bench import settings
    from bench.run_record import RunRecord, check_config_file, check_out_dir
    from bench.table_limits import path_limits
    from procedures import registry

    sig = PROCESS
    with sig.deferred():  # until the directory is known to take the record
        check_out_dir(out_dir)
    backend = "sim" if sim else "hardware"
    record = RunRecord(out_dir, procedure, backend, None)
    try:
        sig.enter("start-up")
        check_config_file(config_file)
        module = registry.get(procedure)
        cfg = settings.load_config(config_file, sets, seed=seed, speed=speed, sim=sim)
        record = RunRecord(out_dir, procedure, backend, cfg)
        try:
            path = module.build_path(cfg)
            path.check(path_limits(cfg.settings))
        except (BenchError, ValueError) as exc:
            code = exc.exit_code if isinstance(exc, BenchError) else ConfigError.exit_code
            reason = str(exc) if isinstance(exc, BenchError) else f"procedure {procedure}: {exc}"
            res = record.result("failed", reason)
            record.write(res)
            return code, res
        aside = _kernels_aside(sim)  # before the recorder's thread starts: it may fork
        try:
            recorder = record.start(  # raw/ names the protocol and rate
                lambda: _open_recorder(out_dir, cfg.settings, sim, procedure))
        except BaseException:
            if aside is not None:
                aside.close(stop=True)
            raise
    except Interrupted as exc:  # before anything opened: the record says so
        from bench.run_report import write_tables_only

        sig.settle()
        res = record.result("aborted", str(exc))
        record.write(res)
        write_tables_only(out_dir, res)
        return EXIT_ABORTED, res
    run = _Run(record, module, path, cfg, sim, quiet, recorder, aside, (config_file, sets),
               result_only)
    try:
        run.execute(live_sink, live_url)
    except BaseException as exc:  # noqa: BLE001 - every way out writes result.json
        run.error = exc
    return run.finish()


class _Run:
    """The phases of a run after its record exists, and how each way out is recorded."""

    def __init__(self, record: RunRecord, module: Any, path: Path, cfg: Config, sim: bool,
                 quiet: bool, recorder: Any, aside: Any = None,
                 given: tuple[str | None, list[str]] = (None, []),
                 result_only: bool = False) -> None:
        self.record, self.module, self.path, self.cfg, self.sim = record, module, path, cfg, sim
        self.aside = aside  # the world kernel compiling in a child process, or None
        self.settings = cfg.settings
        self.quiet, self.recorder = quiet, recorder
        self.outcome: RunOutcome | None = None
        self.error: BaseException | None = None
        self.chain: Chain | None = None
        self.given = given  # --config and --set: a first hardware run compiles with them
        self.sim_hw: Hardware | None = None
        self.live: Any = None
        self.result_only = result_only  # no Rerun recording, no figures (run_session's)
        self.health: Any = None
        self.rate_hz = float(self.settings.imu.rate_hz)

    def execute(self, live_sink: str, live_url: str | None) -> None:
        from bench.command_log import CommandLog
        from bench.hardware import open_hardware
        from bench.outcome import RunOutcome
        from bench.progress import Progress
        from bench.runner import Runner

        sig, cfg, procedure = PROCESS, self.cfg, self.record.procedure
        # a lockstep simulation's file-only recording is written at its end
        held = self.sim and not self.settings.sim.speed and live_sink == "none"
        with self.aside or contextlib.nullcontext():  # waits for the world's compile
            sig.enter("loading kernels")
            if not self.sim and not first_run.chain_compiled(procedure):
                first_run.compile_chain(procedure, *self.given, self.quiet)
            if not self.quiet and kernels_uncompiled():
                print("bench: first run on this machine: compiling the navigation and "
                      "simulation kernels (about 15 s, cached for the next runs)",
                      file=sys.stderr, flush=True)
            for kernels in KERNEL_IMPORTS:  # numba and the compiled loops, before any device
                importlib.import_module(kernels)
            load = functools.partial(_load_device_kernels, self.settings, self.sim)
            if self.aside is not None and self.aside.compiling:
                self.aside.behind(load)  # the world kernel's compile keeps its core
                # and this process has time to spare
                self.aside.behind(functools.partial(_import_ahead, held))
            else:
                load()
            self.chain = chain = self.module.make_chain(cfg)
        if chain.needs_truth and not self.sim:
            raise ConfigError(f"procedure {procedure}: this setting navigates from the "
                              "simulated truth (alignment = truth): expected --sim")
        sig.enter("opening devices")
        recorder, progress = self.recorder, None
        try:
            if not self.result_only:
                self.live = _open_live(self.record.out_dir, live_sink, live_url, held)
            progress = Progress(procedure, self.path.duration_s, enabled=not self.quiet)
            command_log = CommandLog(recorder)
            with open_hardware(self.settings, self.sim, raw_sink=recorder,
                               command_log=command_log) as up:
                hw: Hardware = up
                if self.live is not None:  # no process is forked from here on
                    self.live.begin()
                if hw.world is not None:  # simulated: nav errors against the world's truth
                    self.sim_hw = hw
                    chain.set_truth(hw.truths_at_imu_times)
                    hw.keep_bias_at_imu_times(tuple(chain.bias_instants_s))
                if self.result_only and hw.imu.batch_samples is not None:
                    # no recording rows to cut reads for: the world in long steps (the
                    # result does not depend on the read size)
                    from bench.settings.sections import RESULT_ONLY_READ_S

                    hw.imu.batch_samples = max(hw.imu.batch_samples, round(
                        RESULT_ONLY_READ_S * float(hw.imu.rate_hz)))
                runner = Runner(self.path, self.settings, hw.imu, hw.table, chain,
                                command_log=command_log, progress=progress, live=self.live,
                                imu_label=hw.imu_label,
                                host_clock=hw.host_clock)  # the sim's lockstep, else None
                sig.enter("running")
                try:
                    self.outcome = runner.run()  # the path, then its processing
                    if not self.sim and self.outcome.status == "completed":
                        first_run.note_compiled(procedure)
                except Interrupted as exc:  # during the processing that follows the path
                    self.outcome = RunOutcome("aborted", str(exc), EXIT_ABORTED, runner.t_s,
                                              runner.samples, {}, exc)
                self.health = hw.imu.health
                self.rate_hz = float(hw.imu.rate_hz)
                if sig.received is not None and self.outcome.status != "aborted":
                    # the signal came as the runner stopped the table: the run is aborted
                    self._abort_outcome(f"stopped by {sig.received} (phase: running)")
        finally:
            with sig.deferred():
                if progress is not None:
                    progress.close()
                recorder.close()

    def _abort_outcome(self, reason: str) -> None:
        assert self.outcome is not None
        self.outcome.status, self.outcome.reason = "aborted", reason
        self.outcome.exit_code = EXIT_ABORTED

    def _terminal(self) -> tuple[str, str | None, int, dict]:
        """(status, reason, exit code, result keys) of the way the run ended."""
        from bench.outcome import classify
        from bench.result import imu_group

        out, err = self.outcome, self.error
        if out is None:  # ended before the runner returned
            status, code = classify(err) if err is not None else ("failed", EXIT_INTERNAL)
            if isinstance(err, ValueError) and not isinstance(err, BenchError):
                from drivers.errors import UsageError

                if not isinstance(err, UsageError):
                    status, code = "failed", EXIT_INTERNAL
            reason = str(err) or type(err).__name__
            if isinstance(err, KeyboardInterrupt) and not isinstance(err, Interrupted):
                reason = f"stopped by SIGINT (phase: {PROCESS.phase})"
            return status, reason, code, {}
        if isinstance(err, Interrupted) and out.status != "aborted":
            self._abort_outcome(str(err))  # stopped after the runner returned
        if out.status == "aborted" and "(phase: " not in (out.reason or ""):
            out.reason = f"{out.reason} (phase: running)"  # stopped in the runner's window
        duration = min(out.t_imu_s, self.path.duration_s)
        kw: dict[str, Any] = {"duration_s": duration, "processing": out.processing,
                              "imu": imu_group(self.rate_hz, out.samples, self.health)}
        if out.stop_failures:
            kw["extra"] = {"stop_failures": out.stop_failures}
        return out.status, out.reason, out.exit_code, kw

    def _truth_keys(self, kw: dict) -> None:
        out = self.outcome
        if self.sim_hw is None or out is None or not out.samples:
            return
        processing = out.processing
        fed_s = min(out.t_imu_s, self.path.duration_s)
        # the alignment a nav-trial reports is the attitude at the start of navigation
        truth_s = (processing.get("navigation") or {}).get("start_s", fed_s)
        from bench.result import run_truth

        kw["truth"] = run_truth(self.sim_hw, processing, truth_s,
                             self.chain.start_truth if self.chain is not None else None)

    def finish(self) -> tuple[int, dict]:
        """Write report.md, then result.json, for the way the run ended; the exit code
        (it and the status always agree)."""
        from bench.run_report import write_run_report, write_tables_only

        sig, record = PROCESS, self.record
        with sig.deferred():  # between the phases a signal waits for the next boundary
            status, reason, code, kw = self._terminal()
        try:
            sig.enter("processing")
            if self.outcome is not None:
                self._truth_keys(kw)
        except Interrupted as exc:
            status, reason, code = "aborted", str(exc), EXIT_ABORTED
        with sig.deferred():
            res = record.result(status, reason, **kw)
        try:
            sig.enter("writing the report")
            if self.live is not None:  # a held recording is written meanwhile, by a child
                with sig.deferred():  # its pid is kept whenever a signal comes
                    self.live.write_aside()
            if self.outcome is None or status == "aborted" or self.result_only:
                # stopped by the operator: out at once (the figures: `bench replay DIR`);
                # or a run nobody keeps the figures of
                write_tables_only(record.out_dir, res)
            else:
                write_run_report(record.out_dir, res, self.chain, self.path)
            if self.live is not None:  # a short run's recording may still be opening:
                self.live.wait_open()  # the record is final once it can take the result
        except Interrupted as exc:
            status, code = "aborted", EXIT_ABORTED
            res = record.result(status, str(exc), **kw)
            with sig.deferred():
                write_tables_only(record.out_dir, res)
        sig.settle()  # from here a signal is recorded only: the record is being made final
        if sig.received is not None and code != EXIT_ABORTED:
            status, code = "aborted", EXIT_ABORTED  # it came while the report was written
            res = record.result(status, f"stopped by {sig.received} (phase: "
                                        f"{sig.phase_at_signal})", **kw)
            write_tables_only(record.out_dir, res)
        record.write(res)
        if self.live is not None:  # the final figures go into the recording, then it closes
            try:
                self.live.log_result(res)
                self.live.close()
            except Exception as exc:  # noqa: BLE001 - the live view never changes a result
                print(f"bench: live view not closed: {exc}", file=sys.stderr)
        err = self.outcome.error if self.outcome is not None else self.error
        if code == EXIT_INTERNAL and err is not None and not isinstance(err, Interrupted):
            raise err
        if self.error is not None and code == EXIT_OK:
            raise self.error
        return code, res


def _open_recorder(out_dir: FsPath, settings: Settings, sim: bool, procedure: str) -> Any:
    from bench.recorder import Recorder

    rec = Recorder(out_dir, durable=not sim)  # real hardware: synced against power loss
    ic = settings.imu
    rec.write_meta(procedure=procedure, protocol=ic.protocol, rate_hz=ic.rate_hz,
                   baudrate=ic.baudrate,
                   transport="direct" if sim and settings.sim.transport == "direct"
                   else "wire")
    return rec


def _open_live(out_dir: FsPath, sink: str, url: str | None, held: bool) -> Any:
    from bench.live import LiveView

    try:
        return LiveView(out_dir, sink=sink, url=url, deferred=True, held=held)
    except Exception as exc:  # noqa: BLE001 - the live view never stops a run
        print(f"bench: live view not available: {exc}", file=sys.stderr)
        return None
