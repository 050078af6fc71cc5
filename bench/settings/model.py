"""The whole configuration as one typed model: the root of the settings schema."""

from __future__ import annotations

from pydantic import model_validator
from pydantic_core import PydanticCustomError

from bench.settings._types import Section, key
from bench.settings.procedures import Procedures
from bench.settings.sections import Imu, Nav, Sim, Site, Table

SECTIONS = ("site", "imu", "table", "nav", "sim", "procedure")


class Settings(Section):
    """Every key of a run, validated once at load; what procedures and drivers read."""

    site: Site = key(Site(), "")
    imu: Imu = key(Imu(), "")
    table: Table = key(Table(), "")
    nav: Nav = key(Nav(), "")
    sim: Sim = key(Sim(), "")
    procedure: Procedures = key(Procedures(), "")

    @model_validator(mode="after")
    def _vibration_below_nyquist(self) -> Settings:
        dist = self.sim.disturbance
        if dist is not None and dist.vibration_band_hz[1] > self.imu.rate_hz / 2.0:
            raise PydanticCustomError(
                "nyquist", f"config key sim.disturbance.vibration_band_hz = "
                f"{list(dist.vibration_band_hz)}: its high end is above half imu.rate_hz "
                f"({self.imu.rate_hz / 2.0:g} Hz)")
        return self

    def procedure_settings(self, name: str) -> Section:
        """The ``[procedure.<name>]`` model of a procedure named as on the command line."""
        for field, info in Procedures.model_fields.items():
            if (info.alias or field) == name:
                return getattr(self.procedure, field)
        raise KeyError(name)
