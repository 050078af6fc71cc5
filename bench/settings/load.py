"""Loading a configuration: layers, ``--set``, one validation, and config.toml.

Layers, last wins: the schema's defaults, the simulated scenario (``scenarios/<name>.toml``
beside this module, sim runs only), the ``--config`` file, ``--set section.key=value``,
then ``--seed``/``--speed``. Tables one or two deep (``[sim]``, ``[sim.noise]``,
``[procedure.<name>]``) merge key by key; a value (a list, an inline table such as a
misalignment map) is replaced whole, except that ``--set`` of one component keeps the
others. After each layer the whole is validated against the schema, so an error names
the layer it came from; the result is a :class:`Config`.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path as FsPath
from typing import Any

from pydantic import ValidationError

from bench.errors import ConfigError
from bench.settings.errors import one_line
from bench.settings.model import Settings
from bench.settings.sections import SCENARIOS

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

SCENARIO_DIR = FsPath(__file__).parent / "scenarios"


class Config(dict):
    """The resolved configuration: the nested dict written as config.toml, and
    ``settings``, the same values as the typed :class:`Settings` that code reads."""

    settings: Settings

    @classmethod
    def of_settings(cls, settings: Settings) -> Config:
        out = cls(settings.model_dump(by_alias=True, exclude_none=True))
        out.settings = settings
        return out


def of(cfg: Any, *, sim: bool = False) -> Settings:
    """The typed settings of ``cfg``. A loaded Config carries them; a plain dict (tests,
    scripts) is resolved here as a layer over the defaults (and, with ``sim``, over its
    scenario): the one place where a dict becomes settings."""
    if isinstance(cfg, Settings):
        return cfg
    if isinstance(cfg, Config) and hasattr(cfg, "settings"):
        return cfg.settings
    return resolve(cfg or {}, sim=sim).settings


def load_scenario(name: str) -> dict:
    """A scenario file as a config-shaped dict (its ``description`` left out)."""
    if name not in SCENARIOS:
        raise ConfigError(f"config key sim.scenario = {name!r}: expected one of "
                          + ", ".join(repr(s) for s in SCENARIOS))
    layer = read_toml(SCENARIO_DIR / f"{name}.toml")
    return {k: v for k, v in layer.items() if k != "description"}


def read_toml(path: str | FsPath) -> dict:
    """A TOML file as a dict; ConfigError naming the file when it is not one."""
    p = FsPath(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {p} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {p} is a directory, expected a TOML file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config file {p} is not UTF-8 text, expected TOML") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {p}: not valid TOML ({exc})") from None


def parse_set(item: str) -> dict:
    """``section.key=value`` (TOML value syntax; a bare word is a string) -> nested dict."""
    name, sep, text = item.partition("=")
    name = name.strip()
    if not sep or "." not in name:
        raise ConfigError(f"--set {item!r}: expected section.key=value, for example "
                          f"sim.seed=3")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    out: dict = {}
    node = out
    parts = name.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return out


# sections that a file or scenario replaces whole (cli.md: "[sim.imu_errors] replaces the
# scenario's sensor errors"); --set still changes one key of them
WHOLE = ("sim.imu_errors",)


def _merge(cfg: dict, layer: dict, *, components: bool, path: str = "") -> None:
    """Write ``layer`` into ``cfg``: sections (one or two deep) key by key, values whole;
    with ``components`` (--set), tables inside values and WHOLE sections key by key too."""
    for k, v in layer.items():
        old = cfg.get(k)
        where = f"{path}.{k}" if path else k
        merge = where.count(".") < 2 and (components or where not in WHOLE)
        if isinstance(v, dict) and isinstance(old, dict) and (merge or components):
            _merge(old, v, components=components, path=where)
        else:
            cfg[k] = copy.deepcopy(v)


# rules between keys: a later layer may still put them right (--set calibration_s=150
# before --set coarse_s=129), so only the whole is held to them
CROSS_KEY = ("coarse", "dir", "nyquist", "rate", "drills")


def _validate(cfg: dict, origin: str, *, cross_key: bool = True) -> Settings | None:
    try:
        return Settings.model_validate(cfg)
    except ValidationError as exc:
        if not cross_key and all(e["type"] in CROSS_KEY for e in exc.errors()):
            return None
        raise one_line(exc, Settings, origin) from None


def _layered(layers: list[tuple[str, dict]], scenario: str | None) -> Config:
    cfg = Settings().model_dump(by_alias=True, exclude_none=True)
    if scenario is not None:
        layers = [(f"scenario {scenario!r}", load_scenario(scenario)), *layers]
    settings: Settings | None = Settings()
    origin = "config"
    for origin, layer in layers:
        if not isinstance(layer, dict):
            raise ConfigError(f"{origin}: expected a table of sections, got {layer!r}")
        _merge(cfg, layer, components=origin.startswith("--set"))
        settings = _validate(cfg, origin, cross_key=False)
    if settings is None:  # only errors between keys are left: they name their keys, and
        settings = _validate(cfg, "")  # no one layer is to blame (not --seed, given last)
    assert settings is not None
    return Config.of_settings(settings)


def _scenario_of(layers: list[tuple[str, dict]]) -> str:
    """The scenario the layers choose (the last that names one), checked."""
    name: Any = Settings().sim.scenario
    origin = "config"
    for where, layer in layers:
        sim = layer.get("sim") if isinstance(layer, dict) else None
        if isinstance(sim, dict) and "scenario" in sim:
            name, origin = sim["scenario"], where
    _validate({"sim": {"scenario": name}}, origin)
    return name


def resolve(layer: dict, *, sim: bool, origin: str = "config") -> Config:
    """Defaults, the layer's scenario when ``sim``, then ``layer`` itself."""
    layers = [(origin, layer)]
    return _layered(layers, _scenario_of(layers) if sim else None)


def load_config(path: str | FsPath | None = None, sets: list[str] | tuple = (), *,
                seed: int | None = None, speed: float | None = None,
                sim: bool = True) -> Config:
    """Resolve the configuration of a run: defaults, scenario, file, --set, --seed/--speed."""
    layers: list[tuple[str, dict]] = []
    if path:
        layers.append((str(path), read_toml(path)))
    layers += [(f"--set {item}", parse_set(item)) for item in sets]
    if seed is not None:
        layers.append(("--seed", {"sim": {"seed": seed}}))
    if speed is not None:
        layers.append(("--speed", {"sim": {"speed": speed}}))
    return _layered(layers, _scenario_of(layers) if sim else None)


def load_recorded(path: str | FsPath) -> Config:
    """A run directory's config.toml: already resolved, so read over the defaults alone
    (no scenario underneath, which would add keys the run did not have)."""
    layer = read_toml(path)
    if not layer:
        raise ConfigError(f"config file {path} is empty, expected the resolved "
                          f"configuration of the run")
    return _layered([(str(path), layer)], None)


def toml_value(v: Any, finite: bool = True) -> str:
    """A TOML literal for a config value (numbers, strings, booleans, lists, inline
    tables). A non-finite number is refused with ``finite`` (a config holds none), else
    written as TOML's nan / inf. TypeError for anything TOML cannot hold."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isfinite(v):
            return repr(v)
        if finite:
            raise ValueError(f"cannot write the non-finite {v!r} to a config")
        return "nan" if v != v else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x, finite) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_value(x, finite)}"
                                for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} as TOML")


def _toml_key(k: str) -> str:
    bare = k and all(c.isalnum() or c in "-_" for c in k)
    return k if bare else json.dumps(k)


def _sections(d: dict, prefix: str = "") -> dict[str, dict]:
    """Nested dict -> {"sim.attitude": {values}}: tables one or two deep are sections."""
    out: dict[str, dict] = {}
    for k, v in d.items():
        path = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict) and path.count(".") < 2:
            out.setdefault(path, {})
            out.update(_sections(v, path))
        else:
            out.setdefault(prefix, {})[k] = v
    return out


def dumps(cfg: dict) -> str:
    """The resolved config as TOML: tables for sections, inline tables for map values.
    Reading it back gives the same values exactly (floats as their repr)."""
    lines: list[str] = []
    for section, values in _sections(dict(cfg)).items():
        if not section or not values:
            continue
        if lines:
            lines.append("")
        lines.append("[" + ".".join(_toml_key(p) for p in section.split(".")) + "]")
        for k, v in values.items():
            lines.append(f"{_toml_key(k)} = {toml_value(v)}")
    return "\n".join(lines) + "\n"


def write_config(cfg: dict, path: str | FsPath) -> None:
    FsPath(path).write_text(dumps(cfg), encoding="utf-8")
