"""The built-in rotation paths, shipped as path files (docs/path-files.md) in this folder.

Each file is its generator's output at the default settings, written by
``bench path export NAME --out procedures/paths/NAME.toml``
(tests/test_path_files.py checks that file and generator agree exactly).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Literal

from bench.errors import ConfigError

if TYPE_CHECKING:  # numpy and the settings schema only when a path is built, not for --help
    from bench.path import Path
    from bench.settings import Config, Settings

# name -> (module, generator function, description)
BUILTINS: dict[str, tuple[str, str, str]] = {
    "self-calibration": (
        "procedures.self_calibration", "generate_path",
        "615 s: 350 s of calibration turns about the three IMU axes (90/180/360 deg, both "
        "directions, equal dwells), then 265 s of forward/reverse azimuth rotation for "
        "fine alignment"),
    "rotation-alignment": (
        "procedures.rotation_alignment", "generate_path",
        "600 s of continuous forward/reverse azimuth rotation (the paper's baseline)"),
    "calibration-19pos": (
        "procedures.calibration_19pos", "generate_path",
        "set-up to (1, -91, -91) deg, then the 19-position systematic calibration: 90 deg "
        "turns of 9 s, dwells of 70 s around the first and 20 s around the others"),
    "spin-check": (
        "procedures.spin_check", "generate_path",
        "inner turn, then outer turn, with rests: the wiring check"),
    "modulation-improved": (
        "procedures.paths", "_modulation_improved",
        "one cycle of the improved 16-position modulation (180 deg turns of 10 s, "
        "80 s dwells); nav-trial repeats it"),
    "modulation-classic": (
        "procedures.paths", "_modulation_classic",
        "one cycle of the classic 16-position modulation (180 deg turns of 10 s, "
        "80 s dwells); nav-trial repeats it"),
}


def _modulation(cfg: object, scheme: Literal["improved", "classic"]) -> Path:
    """The generator's modulation cycle of ``scheme`` under cfg's turn settings (the
    generator alone: a ``path_file`` does not apply)."""
    from bench.settings import of
    from procedures import nav_trial

    given = of(cfg)
    return nav_trial.modulation_cycle(
        given.model_copy(update={"nav": given.nav.model_copy(update={"scheme": scheme})}),
        generator_only=True)


def _modulation_improved(cfg: object) -> Path:
    return _modulation(cfg, "improved")


def _modulation_classic(cfg: object) -> Path:
    return _modulation(cfg, "classic")


def generate(name: str, cfg: Config | Settings | dict | None = None) -> Path:
    """The built-in path ``name`` from its generator under cfg's settings."""
    if name not in BUILTINS:
        raise ConfigError(f"unknown built-in path {name!r}, expected one of "
                          f"{', '.join(BUILTINS)}")
    module, func, _ = BUILTINS[name]
    return getattr(importlib.import_module(module), func)(cfg or {})


def file_name(name: str) -> str:
    return f"{name}.toml"
