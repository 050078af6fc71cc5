"""One ``bench run``: resolve the config, check the path, bring the hardware up, run,
and write the terminal record (result.json), whatever way the run ends.

Order matters for safety: the config and the path are checked before any device is
opened (exit 2 with nothing sent); result.json is written on every way out.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

from bench.contracts import Chain, Hardware, Truth
from bench.errors import EXIT_INTERNAL, EXIT_OK, BenchError, ConfigError

if TYPE_CHECKING:
    from bench.path import Path

log = logging.getLogger("bench.session")


def _truth(hw: Hardware, processing: dict, t_s: float, known: Truth | None = None) -> dict:
    """True values from the world for the groups the processing produced, at t_s.

    The alignment chains report the attitude of the sensor block (C_r^n) at the end of
    the data, so the truth is C_r^n at that IMU time; heading on the chain's branch."""
    import math

    from bench.nav.attitude import euler_from_dcm
    from bench.result import truth_groups

    assert hw.world is not None  # simulated runs only
    errors = hw.world.settings.errors.to_dict()
    attitude = None
    tr = known if known is not None else hw.truth_at_imu_time(t_s)
    if tr is not None:
        h, p, r = (math.degrees(a) for a in euler_from_dcm(tr["c_rn"]))
        est = (processing.get("alignment") or {}).get("heading_deg")
        if isinstance(est, (int, float)):
            h = est + ((h - est + 180.0) % 360.0 - 180.0)
        attitude = {"heading": h, "pitch": p, "roll": r}
    return truth_groups(processing, errors, attitude)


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


def run_session(procedure: str, out_dir: FsPath, *, config_file: str | None = None,
                sets: list[str] | tuple = (), seed: int | None = None,
                speed: float | None = None, sim: bool = False, live_sink: str = "none",
                live_url: str | None = None, quiet: bool = False) -> tuple[int, dict]:
    """Run ``procedure``; return (exit code, result dict). Writes out_dir/result.json."""
    from bench import config
    from bench.command_log import CommandLog
    from bench.outcome import classify
    from bench.result import build_result, imu_group, write_result
    from bench.runner import Runner
    from bench.table_limits import path_limits
    from procedures import registry

    module = registry.get(procedure)
    cfg = config.load_config(config_file, list(sets), seed=seed, speed=speed, sim=sim)
    backend = "sim" if sim else "hardware"
    out_dir = FsPath(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config.write_config(cfg, out_dir / "config.toml")

    live = None

    def terminal(status: str, reason: str | None, code: int, **kw: Any) -> tuple[int, dict]:
        res = build_result(procedure, status, reason, backend, kw.get("duration_s", 0.0),
                           kw.get("imu", imu_group(cfg["imu"]["rate_hz"], 0, None)),
                           kw.get("processing"), kw.get("truth"), kw.get("extra"))
        write_result(out_dir, res)
        if live is not None:  # the final figures go into the recording too, then it closes
            live.log_result(res)
            live.close()
        return code, res

    try:
        path = module.build_path(cfg)
        path.check(path_limits(cfg))
    except BenchError as exc:
        return terminal("failed", str(exc), exc.exit_code)
    except ValueError as exc:
        return terminal("failed", f"procedure {procedure}: {exc}", ConfigError.exit_code)

    if not quiet and kernels_uncompiled():
        print("bench: first run on this machine: compiling the navigation and simulation "
              "kernels (about 15 s, cached for the next runs)", file=sys.stderr, flush=True)
    outcome = None
    error: BaseException | None = None
    sim_hw: Hardware | None = None
    health = None
    rate_hz = float(cfg["imu"]["rate_hz"])
    live = _open_live(out_dir, live_sink, live_url, procedure)
    progress = None
    chain: Chain | None = None
    try:
        from bench.hardware import open_hardware
        from bench.progress import Progress

        recorder = _open_recorder(out_dir, cfg, sim)
        command_log = CommandLog(recorder)
        progress = Progress(procedure, path.duration_s, enabled=not quiet)
        chain = module.make_chain(cfg)
        if chain.needs_truth and not sim:
            raise ConfigError(f"procedure {procedure}: this setting navigates from the "
                              "simulated truth (alignment = truth): expected --sim")
        with open_hardware(cfg, sim, raw_sink=recorder, command_log=command_log) as up:
            hw: Hardware = up
            if hw.world is not None:  # simulated: nav errors against the world's truth
                sim_hw = hw
                chain.set_truth(hw.truth_at_imu_time)
            runner = Runner(path, cfg, hw.imu, hw.table, chain, command_log=command_log,
                            progress=progress, live=live, imu_label=hw.imu_label,
                            host_clock=hw.host_clock)  # the sim's lockstep, else None
            outcome = runner.run()
            health = hw.imu.health
            rate_hz = float(hw.imu.rate_hz)
        if recorder is not None:
            recorder.close()
    except BaseException as exc:  # noqa: BLE001 - every way out writes result.json
        error = exc
    finally:
        if progress is not None:
            progress.close()

    if outcome is None:  # bring-up failed before the runner could start
        assert error is not None  # the runner returns an outcome on every other way out
        status, code = classify(error)
        reason = str(error) or type(error).__name__
        if isinstance(error, ValueError) and not isinstance(error, BenchError):
            from drivers.errors import UsageError

            if not isinstance(error, UsageError):
                status, code = "failed", EXIT_INTERNAL
        code, res = terminal(status, reason, code)
        if code == EXIT_INTERNAL:
            raise error
        return code, res

    processing = outcome.processing
    fed_s = min(outcome.t_imu_s, path.duration_s) if outcome.samples else 0.0
    # the alignment a nav-trial reports is the attitude at the start of navigation
    truth_s = (processing.get("navigation") or {}).get("start_s", fed_s) if fed_s else 0.0
    start_truth = chain.start_truth if chain is not None else None
    truth = _truth(sim_hw, processing, truth_s, start_truth) \
        if sim_hw is not None and fed_s else None
    extra = {}
    if outcome.stop_failures:
        extra["stop_failures"] = outcome.stop_failures
    code, res = terminal(outcome.status, outcome.reason, outcome.exit_code,
                         duration_s=min(outcome.t_imu_s, path.duration_s),
                         imu=imu_group(rate_hz, outcome.samples, health),
                         processing=processing, truth=truth, extra=extra)
    _report(out_dir, res, procedure, chain, path)
    if outcome.exit_code == EXIT_INTERNAL and outcome.error is not None:
        raise outcome.error
    if error is not None and code == EXIT_OK:
        raise error
    return code, res


def _open_recorder(out_dir: FsPath, cfg: dict, sim: bool) -> Any:
    from bench.recorder import Recorder

    rec = Recorder(out_dir)
    ic = cfg["imu"]
    rec.write_meta(protocol=ic["protocol"], rate_hz=ic["rate_hz"], baudrate=ic["baudrate"],
                   transport="direct" if sim and cfg["sim"]["transport"] == "direct"
                   else "wire")
    return rec


def _open_live(out_dir: FsPath, sink: str, url: str | None, procedure: str) -> Any:
    from bench.live import LiveView

    try:
        return LiveView(out_dir, sink=sink, url=url)
    except Exception as exc:  # noqa: BLE001 - the live view never stops a run
        print(f"bench: live view not available: {exc}", file=sys.stderr)
        return None


_CONVERGENCE_GROUPS = {"accel_bias_ug": ("accel bias", "ug"),
                       "gyro_scale_factor_ppm": ("gyro SF", "ppm"),
                       "gyro_misalignment_arcsec": ("gyro mis", "arcsec")}


def _convergence_history(history: dict, result: dict) -> dict:
    """An alignment chain's estimate/sigma history in the report's form, on the filter's
    own time axis: the reverse pass (t_s back to 0), then forward from 0."""
    import numpy as np

    t = np.asarray(history["t_s"], dtype=float)
    if t.size < 2:
        return {}
    elapsed = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(t)))])
    truth = (result.get("truth") or {}).get("calibration") or {}
    est, sig, tru, units = {}, {}, {}, {}
    for group, (label, unit) in _CONVERGENCE_GROUPS.items():
        g = history["groups"].get(group)
        if not g or group not in (result.get("calibration") or {}):
            continue
        for k, name in enumerate(g["names"]):
            key = f"{label} {name}"
            est[key] = np.asarray(g["values"])[:, k]
            sig[key] = np.asarray(g["sigmas"])[:, k]
            units[key] = unit
            if name in truth.get(group, {}):
                tru[key] = truth[group][name]
    if not est:
        return {}
    return {"calibration": {"time_s": elapsed, "estimates": est, "sigma": sig,
                            "truth": tru, "units": units,
                            "xlabel": "filter time (reverse pass from t_s to 0, then "
                                      "forward), s"}}


def _report(out_dir: FsPath, result: dict, procedure: str, chain: Chain | None,
            path: Path) -> None:
    from bench.report import write_report

    try:
        histories = chain.history() if chain is not None else None
        if isinstance(histories, dict) and "groups" in histories:  # an alignment chain
            histories = _convergence_history(histories, result)
        write_report(out_dir, result, histories or None, path=path)
    except Exception as exc:  # noqa: BLE001 - a report problem never changes the result
        log.warning("report.md not written: %s", exc)
        print(f"bench: report.md not written: {exc}", file=sys.stderr)
