"""A recorded run's directory, checked before anything reads it, and judged after.

``bench replay``, ``bench export`` and ``bench campaign replay`` open a recording here
(``open_recording``), so they refuse the same recordings in one line naming the file
(exit 2): config.toml, raw/meta.json (present, each field the readers use of the right
type and range, and agreeing with config.toml) and result.json garbled, the IMU data
missing or empty. Once decoded, a recording that holds less than its run read (it ends
before the path's end of a completed run, or decodes with more CRC errors or lost
samples than result.json counts) is named by the same words (``shortfall``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

from bench.errors import EXIT_FAULT, BenchError, ConfigError

TOL_S = 1e-9
# the health counters of result.json's imu group, as a reason names them
_COUNTERS = {"crc_errors": "CRC errors", "lost_samples": "lost samples",
             "invalid_samples": "invalid samples", "duplicates": "duplicates"}
_TRANSPORTS = ("wire", "direct")
_MAX_CAN_ID = 0x1FFFFFFF - 2  # a sample's three frames at base_id + 0/1/2


class RecordingShort(BenchError):
    """A recording that holds less than its run read (exit 4, as a replay of it)."""

    exit_code = EXIT_FAULT


@dataclass(frozen=True)
class Recording:
    """A recorded run, checked: its original result ({} if none), raw/meta.json, the
    procedure, the configuration as recorded and its procedure module."""

    run_dir: FsPath
    original: dict
    meta: dict
    procedure: str
    cfg: Any
    module: Any

    @property
    def data(self) -> FsPath:
        """The IMU data file: raw/imu.log (CAN) or raw/imu.bin (serial)."""
        return imu_data_file(self.run_dir / "raw", self.cfg.settings.imu.protocol)

    def imu(self) -> Any:
        """The recording as a ``ReplayImu``, at the protocol and rate config.toml records
        (raw/meta.json agrees with them: checked)."""
        from drivers.imu.replay import ReplayImu

        ic = self.cfg.settings.imu
        return ReplayImu(self.run_dir / "raw", protocol=ic.protocol, rate_hz=ic.rate_hz)


def open_recording(run_dir: FsPath) -> Recording:
    """``run_dir`` as a checked recording; ConfigError (exit 2) naming what is missing,
    garbled or disagrees."""
    from bench import pathfile, settings
    from procedures import registry

    original, meta = check_run_dir(run_dir)
    procedure = meta.get("procedure") or original.get("procedure")
    if not isinstance(procedure, str):
        raise ConfigError(f"{run_dir}: neither raw/meta.json nor result.json names the "
                          f"procedure")
    module = registry.get(procedure)
    # as recorded, nothing added; a path file: the copy the run kept
    cfg = pathfile.recorded(settings.load_recorded(run_dir / "config.toml"), procedure,
                            run_dir)
    ic = cfg.settings.imu
    check_recorded_imu(run_dir / "raw", meta, original, ic.protocol, ic.rate_hz)
    return Recording(run_dir, original, meta, procedure, cfg, module)


def _read_json(path: FsPath) -> dict:
    """A JSON object file of a recorded run; ConfigError (exit 2) naming it if garbled."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: garbled ({exc}); expected the JSON a bench run "
                          f"writes") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: garbled (a JSON {type(data).__name__}); expected the "
                          f"JSON object a bench run writes")
    return data


def check_run_dir(run_dir: FsPath) -> tuple[dict, dict]:
    """(original result or {}, raw/meta.json) of a recorded run; ConfigError (exit 2)
    naming what is missing, garbled or empty."""
    from bench.run_record import check_config_file

    cfg_path, raw_dir = run_dir / "config.toml", run_dir / "raw"
    if not run_dir.is_dir():
        raise ConfigError(f"{run_dir}: not a directory; expected the output directory of "
                          f"a bench run")
    if not cfg_path.is_file() or not raw_dir.is_dir():
        raise ConfigError(f"{run_dir} is not a recorded run: expected config.toml and raw/ "
                          f"in it")
    check_config_file(cfg_path, what="recorded config")
    if not cfg_path.read_text(encoding="utf-8").strip():
        raise ConfigError(f"{cfg_path}: empty; expected the resolved configuration the "
                          f"run wrote")
    meta_path = raw_dir / "meta.json"
    if not meta_path.is_file():
        raise ConfigError(f"{meta_path}: missing; expected the recording's description "
                          f"(procedure, IMU protocol and rate) the recorder writes")
    meta = _read_json(meta_path)
    check_meta_fields(meta_path, meta)
    res_path = run_dir / "result.json"
    original = _read_json(res_path) if res_path.is_file() else {}
    return original, meta


def _shown(value: object) -> str:
    return json.dumps(value) if isinstance(value, str) else repr(value)


def check_meta_fields(meta_path: FsPath, meta: dict) -> None:
    """ConfigError (exit 2) for a field of raw/meta.json the readers use that is not of
    its type and range: procedure, protocol (names), rate_hz (a positive finite number),
    transport (wire or direct), base_id (a CAN id). Absent fields are taken from
    config.toml or result.json."""
    def bad(key: str, expected: str) -> ConfigError:
        return ConfigError(f"{meta_path}: {key} = {_shown(meta[key])}: expected {expected}")

    for key in ("procedure", "protocol"):
        if key in meta and not (isinstance(meta[key], str) and meta[key]):
            raise bad(key, "a name, as the recorder writes it")
    if "rate_hz" in meta and not _positive(meta["rate_hz"]):
        raise bad("rate_hz", "a positive finite number (the IMU's sample rate in Hz)")
    if "transport" in meta and meta["transport"] not in _TRANSPORTS:
        raise bad("transport", " or ".join(map(_shown, _TRANSPORTS)))
    base = meta.get("base_id")
    if "base_id" in meta and not (_number(base) and isinstance(base, int)
                                  and 0 <= base <= _MAX_CAN_ID):
        raise bad("base_id", f"a CAN id from 0 to {_MAX_CAN_ID:#x}")


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _positive(value: object) -> bool:
    """A positive finite number (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value) and value > 0


def imu_data_file(raw_dir: FsPath, protocol: str) -> FsPath:
    """The IMU data file of a recording: imu.log (CAN) or imu.bin (serial)."""
    return raw_dir / ("imu.log" if protocol == "can-imu" else "imu.bin")


def require_imu_data(run_dir: FsPath) -> None:
    """ConfigError (exit 2) when ``run_dir/raw`` holds no IMU data file at all: a
    ``sim.transport = "direct"`` run records none, and there is nothing to read."""
    raw = run_dir / "raw"
    if not any(imu_data_file(raw, p).is_file() for p in ("kvh1750", "can-imu")):
        raise ConfigError(f"{run_dir}: raw/ holds no IMU data (imu.bin or imu.log): a "
                          "sim.transport = \"direct\" run records none; expected a run "
                          "through the wire or on hardware")


def check_recorded_imu(raw_dir: FsPath, meta: dict, original: dict, protocol: str,
                       rate_hz: float) -> None:
    """ConfigError (exit 2) when raw/ cannot hold the IMU data the run read: meta.json
    names another protocol or rate than config.toml, or the data file is missing or empty
    where the run's result counts samples. A run killed before its IMU streamed has none,
    and replays as no samples."""
    meta_path = raw_dir / "meta.json"
    meta_protocol = meta.get("protocol")
    if meta_protocol and meta_protocol != protocol:
        raise ConfigError(f"{meta_path}: protocol {meta_protocol!r}, but config.toml "
                          f"records imu.protocol = {protocol!r}; expected the protocol the "
                          f"run recorded with")
    if "rate_hz" in meta and float(meta["rate_hz"]) != float(rate_hz):
        raise ConfigError(f"{meta_path}: rate_hz = {meta['rate_hz']!r}: expected the rate "
                          f"config.toml records ({rate_hz:g} Hz)")
    data = imu_data_file(raw_dir, protocol)
    size_bytes = data.stat().st_size if data.is_file() else None
    if size_bytes or original.get("status") in (None, "running"):
        return  # killed (no result): replays as what it holds, aborted
    counted = (original.get("imu") or {}).get("samples") or 0
    if meta.get("transport") == "direct":
        why = "a sim.transport = \"direct\" run records none"
    elif counted or original.get("status") == "completed":
        why = f"result.json counts {counted} samples"
    else:
        return
    raise ConfigError(f"{data}: {'missing' if size_bytes is None else 'empty'} ({why}); "
                      f"expected the raw IMU data of a run through the wire or on hardware")


def damage(original: dict, now: dict, resyncs: int, data: FsPath) -> str | None:
    """Why the recording decodes worse than the run read it (more CRC errors, lost
    samples, ... than its result counts), or None: the recorder keeps every byte, so a
    replay of an intact recording counts what the run counted."""
    counted = original.get("imu")
    if not isinstance(counted, dict):
        return None
    worse = [k for k in _COUNTERS if now[k] > int(counted.get(k) or 0)]
    if not worse:
        return None
    seen = ", ".join(f"{now[k]} {_COUNTERS[k]}" for k in worse)
    before = ", ".join(f"{int(counted.get(k) or 0)} {_COUNTERS[k]}" for k in worse)
    return (f"{data}: damaged: its bytes decode with {seen} and {resyncs} resyncs, where "
            f"the run counted {before}")


def ends_before(t_s: float, duration_s: float, data: FsPath) -> str:
    """The recording's end, before the path's."""
    return (f"{data}: recording ends at IMU time {t_s:.3f} s, before the path's end "
            f"{duration_s:g} s")


def incomplete(original: dict, t_s: float, duration_s: float, data: FsPath) -> str | None:
    """Why a completed run's recording, ending at ``t_s``, is incomplete; or None."""
    if original.get("status") != "completed" or t_s >= duration_s - TOL_S:
        return None
    return f"{ends_before(t_s, duration_s, data)}, where the run completed: the " \
           f"recording is incomplete"


def shortfall(original: dict, now: dict, resyncs: int, t_s: float, duration_s: float,
              data: FsPath) -> str | None:
    """Why the decoded recording (health ``now``, ending at ``t_s``) holds less than its
    run read, or None."""
    parts = (damage(original, now, resyncs, data),
             incomplete(original, t_s, duration_s, data))
    return "; ".join(p for p in parts if p) or None
