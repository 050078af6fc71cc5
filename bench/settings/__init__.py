"""The settings schema: every configuration key declared once, validated once at load.

- :mod:`bench.settings.sections`: ``[site]``, ``[imu]``, ``[table]``, ``[nav]``, ``[sim.*]``;
- :mod:`bench.settings.procedures`: each ``[procedure.<name>]``;
- :mod:`bench.settings.model`: :class:`Settings`, the whole;
- :mod:`bench.settings.load`: layers, ``--set``, errors of one line, config.toml;
- :mod:`bench.settings.reference`: docs/config.md, generated from the models.

Procedures and drivers take ``of(cfg)`` (typed, frozen) and never check a value again.
This package imports nothing of the project but ``bench.errors``, ``bench.nav``, the
bench's bounds on any motion (``bench.table_limits``) and the drivers' own rules it
states once: the IMU protocols' rates (``drivers.imu.rates``), the watchdog time
(``drivers.table.base``) and their error (``drivers.errors``).
"""

from bench.settings.load import (
    Config,
    dumps,
    load_config,
    load_recorded,
    load_scenario,
    of,
    parse_set,
    read_toml,
    resolve,
    write_config,
)
from bench.settings.model import Settings

__all__ = ["Config", "Settings", "dumps", "load_config", "load_recorded", "load_scenario",
           "of", "parse_set", "read_toml", "resolve", "write_config"]
