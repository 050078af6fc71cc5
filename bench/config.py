"""The bench configuration: TOML with a default for every key, validated (cli.md).

Layers, last wins: the schema defaults below, then the simulated scenario's defaults
(``drivers/sim/scenarios/<name>.toml``, sim runs), then the ``--config`` file, then
``--set section.key=value`` overrides. Every key is checked against the schema: an
unknown key or a value outside its range raises :class:`ConfigError` naming the key,
the allowed range, and for a typo the nearest known key. The result is a plain nested
dict (``cfg["sim"]["attitude"]["heading_deg"]``), written back as ``config.toml``.
"""

from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

from bench.errors import ConfigError

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]


@dataclass(frozen=True)
class Key:
    """One configuration key: its default, what it allows, and what it means.

    ``allowed`` is ``(lo, hi)`` for numbers, a tuple of strings for choices, an int
    for a list's length, a tuple of component names for a vector/map, or None."""

    default: Any
    allowed: Any = None
    help: str = ""


OFF = -1.0  # fault times: a negative time means "never"
VEC3 = ("x", "y", "z")

SCHEMA: dict[str, dict[str, Key]] = {
    "site": {
        "latitude_deg": Key(39.9, (-89.9, 89.9), "site latitude"),
        "longitude_deg": Key(116.4, (-180.0, 360.0), "site longitude"),
        "height_m": Key(50.0, (-500.0, 10000.0), "site height above the ellipsoid"),
    },
    "imu": {
        "backend": Key("serial", ("serial", "can"), "transport of the IMU"),
        "protocol": Key("kvh1750", ("kvh1750", "stim300", "can-imu"), "wire protocol"),
        "port": Key("/dev/ttyUSB0", None, "serial URL or can://iface/channel"),
        "baudrate": Key(921600, (1200, 16_000_000), "serial baud rate"),
        "rate_hz": Key(200, (100, 1000), "sample rate"),
        "silence_s": Key(0.5, (0.05, 10.0), "longest wait for a byte before a fault"),
        "max_lost_fraction": Key(0.001, (0.0, 1.0),
                                 "lost samples allowed, as a fraction of the slots so far"),
        "max_lost_samples": Key(20, (0, 10_000_000), "lost samples always tolerated"),
    },
    "table": {
        "protocol": Key("scpi-table", ("scpi-table", "cia402"), "turntable protocol"),
        "port": Key("socket://192.0.2.10:9888", None, "socket://host:port, serial or can://"),
        "max_rate_deg_s": Key(30.0, (0.001, 1000.0), "axis rate limit"),
        "max_accel_deg_s2": Key(30.0, (0.001, 1000.0), "axis acceleration limit"),
        "inner_travel_deg": Key([], 2, "inner-axis stops [lo, hi]; [] for none"),
        "outer_travel_deg": Key([], 2, "outer-axis stops [lo, hi]; [] for none"),
        "timeout_s": Key(1.0, (0.01, 30.0), "reply timeout per command"),
        "position_tolerance_deg": Key(0.01, (1e-6, 10.0),
                                      "in-position: |actual - planned| at most this"),
        "settle_timeout_s": Key(5.0, (0.0, 600.0),
                                "IMU time allowed past a move's planned end to be in position"),
    },
    "nav": {
        "duration_s": Key(11880.0, (1.0, 1.0e6), "navigation trial length"),
        "scheme": Key("improved", ("improved", "classic"), "16-position scheme"),
    },
    "sim": {
        "scenario": Key("paper", ("paper", "realistic", "disturbed", "lab"),
                        "simulated scenario"),
        "seed": Key(1, (0, 2**63 - 1), "seed of the one random generator"),
        "transport": Key("wire", ("wire", "direct"), "emulators on a wire, or in-process"),
        "speed": Key(0.0, (0.0, 1000.0), "pace x real time; 0 = as fast as read"),
        "batch_samples": Key(10, (1, 10000), "samples per batch (direct transport)"),
    },
    "sim.attitude": {
        "heading_deg": Key(1.0, (-360.0, 360.0), "base heading"),
        "pitch_deg": Key(0.5, (-90.0, 90.0), "base pitch"),
        "roll_deg": Key(0.2, (-180.0, 180.0), "base roll"),
    },
    "sim.imu_errors": {
        "accel_bias_ug": Key([80.0, 95.0, 70.0], VEC3, "true accelerometer bias"),
        "accel_scale_factor_ppm": Key([68.0, -75.0, 100.0], VEC3, ""),
        "accel_misalignment_arcsec": Key({"yx": 2.0, "zx": 10.0, "zy": -12.0},
                                         ("yx", "zx", "zy"), ""),
        "gyro_drift_deg_h": Key([0.02, 0.01, -0.015], VEC3, ""),
        "gyro_scale_factor_ppm": Key([80.0, -95.0, -120.0], VEC3, ""),
        "gyro_misalignment_arcsec": Key({"xy": 15.0, "xz": 18.0, "yx": -30.0, "yz": 20.0,
                                         "zx": 25.0, "zy": -15.0},
                                        ("xy", "xz", "yx", "yz", "zx", "zy"), ""),
    },
    "sim.faults": {
        "imu_silence_at_s": Key(OFF, (OFF, 1.0e7), "IMU stops sending at this IMU time"),
        "imu_silence_s": Key(5.0, (0.0, 1.0e7), "how long the IMU stays silent"),
        "imu_corrupt_rate": Key(0.0, (0.0, 0.5), "probability of flipping each byte"),
        "imu_invalid_rate": Key(0.0, (0.0, 0.99), "probability that a sample's own status "
                                "marks its gyros invalid"),
        "imu_nan_rate": Key(0.0, (0.0, 0.99), "probability that a sample's gyro x is NaN "
                            "(kvh1750)"),
        "imu_duplicate_rate": Key(0.0, (0.0, 0.99), "probability that a sample is sent "
                                  "twice"),
        "table_no_reply_at_s": Key(OFF, (OFF, 1.0e7), "table stops replying at this time"),
        "interlock_trip_at_s": Key(OFF, (OFF, 1.0e7), "interlock opens at this time"),
        "interlock_trip_axis": Key(1, (1, 2), "axis whose interlock trips"),
    },
}

TOP_SECTIONS = ("site", "imu", "table", "nav", "sim", "procedure")


def procedure_schema() -> dict[str, dict[str, Key]]:
    """``procedure.<name>`` sections from each registered procedure's SETTINGS."""
    from procedures.registry import available

    out = {}
    for name, module in available().items():
        settings = getattr(module, "SETTINGS", {}) or {}
        out[f"procedure.{name}"] = {k: Key(*_spec(v)) for k, v in settings.items()}
    return out


def _spec(v: Any) -> tuple:
    v = tuple(v) if isinstance(v, (tuple, list)) else (v,)
    return (v + (None, ""))[:3]


def full_schema(scenario_keys: dict[str, dict] | None = None) -> dict[str, dict[str, Key]]:
    """The schema, plus procedure sections and any extra keys a scenario file defines."""
    schema = {s: dict(keys) for s, keys in SCHEMA.items()}
    schema.update(procedure_schema())
    for section, values in (scenario_keys or {}).items():
        keys = schema.setdefault(section, {})
        for k, v in values.items():
            allowed = tuple(v) if isinstance(v, dict) else len(v) if isinstance(v, list) \
                else None
            keys.setdefault(k, Key(v, allowed, "from the scenario"))
    return schema


def _flatten(d: dict, prefix: str = "") -> dict[str, dict]:
    """Nested dict -> {"sim.attitude": {leaves}}. Tables one or two deep are sections
    (``[sim]``, ``[sim.attitude]``, ``[procedure.<name>]``); deeper ones are values
    (inline maps such as the misalignments)."""
    out: dict[str, dict] = {}
    for k, v in d.items():
        path = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict) and path.count(".") < 2:
            if not v:
                out.setdefault(path, {})  # an empty section is still a section
            out.update(_flatten(v, path))
        else:
            out.setdefault(prefix, {})[k] = v
    return out


def _suggest(name: str, known: list[str]) -> str:
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def check_value(qualified: str, key: Key, value: Any) -> Any:
    """Return the value normalised to the key's type, or raise ConfigError naming it."""
    default, allowed = key.default, key.allowed
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"config key {qualified}: expected true or false, got {value!r}")
        return value
    if isinstance(default, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config key {qualified}: expected a number, got {value!r}")
        if isinstance(default, int) and not isinstance(default, bool) and \
                isinstance(value, float):
            if not value.is_integer():
                raise ConfigError(f"config key {qualified}: expected an integer, got {value!r}")
            value = int(value)
        if isinstance(default, float):
            value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"config key {qualified}: expected a finite number, got {value!r}")
        if isinstance(allowed, tuple) and len(allowed) == 2 and \
                all(isinstance(a, (int, float)) for a in allowed):
            lo, hi = allowed
            if not lo <= value <= hi:
                raise ConfigError(f"config key {qualified} = {value!r} is out of range: "
                                  f"expected {lo:g} to {hi:g}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"config key {qualified}: expected a string, got {value!r}")
        if isinstance(allowed, tuple) and allowed and value not in allowed:
            raise ConfigError(f"config key {qualified} = {value!r}: expected one of "
                              + ", ".join(repr(a) for a in allowed) + _suggest(value, allowed))
        return value
    if isinstance(default, dict) or (isinstance(allowed, tuple) and default is not None
                                     and isinstance(default, list) and allowed and
                                     all(isinstance(a, str) for a in allowed)):
        return _check_components(qualified, key, value)
    if isinstance(default, list):
        if not isinstance(value, list) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
            raise ConfigError(f"config key {qualified}: expected a list of numbers, "
                              f"got {value!r}")
        if isinstance(allowed, int) and value and len(value) != allowed:
            raise ConfigError(f"config key {qualified}: expected {allowed} numbers "
                              f"(or [] for none), got {len(value)}")
        return [float(x) for x in value]
    return value


def _check_components(qualified: str, key: Key, value: Any) -> Any:
    """Vectors/maps of named components: a list in order, or a table by name."""
    names = key.allowed
    as_map = isinstance(key.default, dict)
    if isinstance(value, list):
        if len(value) != len(names):
            raise ConfigError(f"config key {qualified}: expected {len(names)} numbers "
                              f"({', '.join(names)}), got {len(value)}")
        items = dict(zip(names, value))
    elif isinstance(value, dict):
        unknown = [k for k in value if k not in names]
        if unknown:
            raise ConfigError(f"config key {qualified}.{unknown[0]}: unknown component, "
                              f"expected one of {', '.join(names)}"
                              + _suggest(unknown[0], list(names)))
        items = {n: value.get(n, 0.0) for n in names}
    else:
        raise ConfigError(f"config key {qualified}: expected {len(names)} numbers, "
                          f"got {value!r}")
    for n, x in items.items():
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ConfigError(f"config key {qualified}.{n}: expected a number, got {x!r}")
    return {n: float(x) for n, x in items.items()} if as_map else \
        [float(items[n]) for n in names]


def defaults(schema: dict[str, dict[str, Key]]) -> dict:
    cfg: dict = {}
    for section, keys in schema.items():
        node = _node(cfg, section)
        for k, key in keys.items():
            node[k] = _copy(key.default)
    return cfg


def _copy(v: Any) -> Any:
    return json.loads(json.dumps(v)) if isinstance(v, (list, dict)) else v


def _node(cfg: dict, section: str) -> dict:
    node = cfg
    for part in section.split("."):
        node = node.setdefault(part, {})
    return node


def merge(cfg: dict, layer: dict, schema: dict[str, dict[str, Key]], origin: str) -> None:
    """Validate ``layer`` (nested) against the schema and write it into ``cfg``."""
    sections = sorted(schema)
    for section, values in _flatten(layer).items():
        if not section:
            raise ConfigError(f"{origin}: key {next(iter(values))!r} is outside any section; "
                              f"expected one of [{'], ['.join(TOP_SECTIONS)}]")
        if section not in schema:
            raise ConfigError(f"{origin}: unknown config section [{section}]"
                              + _suggest(section, sections))
        node = _node(cfg, section)
        for k, v in values.items():
            qualified = f"{section}.{k}"
            key = schema[section].get(k)
            if key is None:
                hint = _suggest(k, list(schema[section]))
                if not hint:
                    hint = _suggest(qualified, [f"{s}.{n}" for s in sections
                                                for n in schema[s]])
                raise ConfigError(f"{origin}: unknown config key {qualified}{hint}")
            if isinstance(v, dict) and isinstance(node.get(k), dict) and \
                    origin.startswith("--set"):
                v = {**node[k], **v}  # --set of one component keeps the others
            node[k] = check_value(qualified, key, v)


def parse_set(item: str, schema: dict[str, dict[str, Key]]) -> dict:
    """``section.key=value`` (TOML value syntax; a bare word is a string) -> nested dict."""
    name, sep, text = item.partition("=")
    name = name.strip()
    if not sep or "." not in name:
        raise ConfigError(f"--set {item!r}: expected section.key=value, "
                          f"for example sim.seed=3")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    section, _, key = name.rpartition(".")
    if section not in schema:
        # a component of a map key: sim.imu_errors.gyro_misalignment_arcsec.xy=3
        parent, _, comp = section.rpartition(".")
        if parent in schema and comp in schema[parent]:
            return _nest(parent, {comp: {key: value}})
    return _nest(section, {key: value})


def _nest(section: str, leaf: dict) -> dict:
    out: dict = {}
    _node(out, section).update(leaf)
    return out


def read_toml(path: str | FsPath) -> dict:
    p = FsPath(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {p} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {p}: not valid TOML ({exc})") from None


def _scenario_layer(name: str) -> dict:
    try:
        from drivers.sim.scenario import load_scenario
    except ModuleNotFoundError:
        return {}
    try:
        layer = load_scenario(name)
    except ValueError as exc:
        raise ConfigError(f"config key sim.scenario: {exc}") from None
    # a scenario file is config-shaped; its top-level "description" is not a key
    return {k: v for k, v in layer.items() if isinstance(v, dict)}


def load_config(path: str | FsPath | None = None, sets: list[str] | tuple = (), *,
                seed: int | None = None, speed: float | None = None,
                sim: bool = True) -> dict:
    """Resolve the configuration of a run: defaults, scenario, file, --set, --seed/--speed."""
    file_layer = read_toml(path) if path else {}
    origin = str(path) if path else "config"
    base = full_schema()
    set_layers = [parse_set(s, base) for s in sets]
    # the scenario is chosen by the file or --set before its defaults are layered in
    scenario = base["sim"]["scenario"].default
    for layer in [file_layer, *set_layers]:
        scenario = layer.get("sim", {}).get("scenario", scenario)
    scenario = check_value("sim.scenario", base["sim"]["scenario"], scenario)
    scen = _scenario_layer(scenario) if sim else {}
    scen_flat = {s: v for s, v in _flatten(scen).items() if s.startswith("sim")}
    schema = full_schema(scen_flat)
    cfg = defaults(schema)
    if scen:
        merge(cfg, scen, schema, f"scenario {scenario!r}")
    merge(cfg, file_layer, schema, origin)
    for item, layer in zip(sets, set_layers):
        merge(cfg, layer, schema, f"--set {item}")
    if seed is not None:
        cfg["sim"]["seed"] = check_value("sim.seed", schema["sim"]["seed"], seed)
    if speed is not None:
        cfg["sim"]["speed"] = check_value("sim.speed", schema["sim"]["speed"], speed)
    return cfg


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}"
                                for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} as TOML")


def _toml_key(k: str) -> str:
    bare = k and all(c.isalnum() or c in "-_" for c in k)
    return k if bare else json.dumps(k)


def dumps(cfg: dict) -> str:
    """The resolved config as TOML; tables for sections, inline tables for map values."""
    lines: list[str] = []
    for section, values in _flatten(cfg).items():
        if not section:
            continue
        if lines:
            lines.append("")
        lines.append("[" + ".".join(_toml_key(p) for p in section.split(".")) + "]")
        for k, v in values.items():
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def write_config(cfg: dict, path: str | FsPath) -> None:
    FsPath(path).write_text(dumps(cfg), encoding="utf-8")


def axis_travel(cfg: dict, axis_name: str) -> tuple[float, float] | None:
    travel = cfg["table"][f"{axis_name}_travel_deg"]
    return (float(travel[0]), float(travel[1])) if travel else None
