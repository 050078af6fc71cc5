"""The settings schema: defaults, layering, one-line errors, config.toml, the generated
reference, and that each key's one range is the one every reader applies."""

from __future__ import annotations

import math
import typing
from pathlib import Path as FsPath

import pytest
import tomllib
from pydantic import BaseModel, ValidationError

from bench import settings
from bench.errors import EXIT_USAGE, ConfigError
from bench.settings import Settings
from bench.settings._schema import unwrap
from bench.settings._types import Components3
from bench.settings.reference import reference_markdown

ROOT = FsPath(__file__).resolve().parents[1]


def test_every_key_has_a_default_matching_cli_md():
    cfg = settings.load_config()
    # values printed in cli.md's example config
    assert cfg["site"] == {"latitude_deg": 39.9, "longitude_deg": 116.4, "height_m": 50.0}
    assert cfg["imu"]["protocol"] == "kvh1750" and cfg["imu"]["rate_hz"] == 200
    assert cfg["imu"]["baudrate"] == 921600
    assert cfg["table"]["protocol"] == "scpi-table"
    assert cfg["table"]["max_rate_deg_s"] == 30 and cfg["table"]["max_accel_deg_s2"] == 30
    assert cfg["nav"] == {"duration_s": 11880.0, "scheme": "improved"}
    assert cfg["sim"]["scenario"] == "paper" and cfg["sim"]["transport"] == "wire"
    assert cfg["sim"]["attitude"] == {"heading_deg": 1.0, "pitch_deg": 0.5, "roll_deg": 0.2}
    e = cfg["sim"]["imu_errors"]
    assert e["accel_bias_ug"] == [80, 95, 70] and e["gyro_scale_factor_ppm"] == [80, -95, -120]
    assert e["gyro_misalignment_arcsec"] == {"xy": 15, "xz": 18, "yx": -30, "yz": 20,
                                             "zx": 25, "zy": -15}


def test_file_then_set_then_seed_override_in_order(tmp_path):
    f = tmp_path / "bench.toml"
    f.write_text("[sim]\nseed = 7\n[imu]\nrate_hz = 500\n[sim.imu_errors]\n"
                 "gyro_misalignment_arcsec = { xy = 1 }\n")
    cfg = settings.load_config(f, ["imu.rate_hz=1000", "sim.attitude.roll_deg=0.3",
                                 "sim.imu_errors.gyro_misalignment_arcsec.zy=-2"], speed=2)
    assert cfg["sim"]["seed"] == 7
    assert cfg["imu"]["rate_hz"] == 1000
    assert cfg["sim"]["attitude"]["roll_deg"] == 0.3
    assert cfg["sim"]["speed"] == 2.0
    # [sim.imu_errors] in a file replaces the errors whole (cli.md); a --set component
    # keeps the rest
    assert cfg["sim"]["imu_errors"]["gyro_misalignment_arcsec"] == {
        "xy": 1.0, "xz": 0.0, "yx": 0.0, "yz": 0.0, "zx": 0.0, "zy": -2.0}
    assert cfg["sim"]["imu_errors"]["accel_bias_ug"] == [0.0, 0.0, 0.0]
    assert settings.load_config(f, seed=11)["sim"]["seed"] == 11
    # the typed settings say the same
    s = cfg.settings
    assert s.imu.rate_hz == 1000 and s.sim.imu_errors.gyro_misalignment_arcsec.zy == -2.0


def test_set_of_one_imu_error_keeps_the_scenario_others():
    cfg = settings.load_config(sets=["sim.imu_errors.accel_bias_ug=[1, 2, 3]"])
    assert cfg["sim"]["imu_errors"]["accel_bias_ug"] == [1.0, 2.0, 3.0]
    assert cfg["sim"]["imu_errors"]["gyro_scale_factor_ppm"] == [80.0, -95.0, -120.0]


def test_scenario_supplies_defaults_that_file_and_set_override(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[sim]\nscenario = 'disturbed'\n[sim.noise]\ngyro_arw_deg_rt_h = 0.001\n")
    s = settings.load_config(f, ["sim.disturbance.vibration_rms_mps=0.002"]).settings
    assert s.sim.quadrature_nodes == 4            # the scenario's
    assert s.sim.noise.gyro_arw_deg_rt_h == 0.001  # the file's
    assert s.sim.noise.accel_white_ug_rt_hz == 10.0  # the scenario's, kept
    assert s.sim.disturbance.vibration_rms_mps == 0.002  # --set
    assert s.sim.disturbance.lever_arm_m == [0.0, 0.3, 0.0]
    # real hardware: no scenario, no simulated noise to derive filter settings from
    hw = settings.load_config(f, sim=False).settings
    assert hw.sim.disturbance is None and hw.sim.noise.gyro_arw_deg_rt_h == 0.001


def test_integer_keys_take_integral_floats_only():
    assert settings.load_config(sets=["imu.rate_hz=500.0"]).settings.imu.rate_hz == 500
    with pytest.raises(ConfigError, match="imu.rate_hz: expected an integer, got 500.5"):
        settings.load_config(sets=["imu.rate_hz=500.5"])
    with pytest.raises(ConfigError) as huge:  # integral, but no 309-digit number quoted
        settings.load_config(sets=["imu.rate_hz=1e308"])
    assert str(huge.value) == ("config key imu.rate_hz = 1e+308 is out of range: "
                               "expected 100 to 1000")


def test_vectors_accept_list_or_named_components():
    a = settings.load_config(sets=["sim.imu_errors.accel_bias_ug=[1, 2, 3]"])
    b = settings.load_config(sets=["sim.imu_errors.accel_bias_ug={x=1, y=2, z=3}"])
    assert a["sim"]["imu_errors"]["accel_bias_ug"] == [1.0, 2.0, 3.0]
    assert b["sim"]["imu_errors"]["accel_bias_ug"] == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("item, words", [
    ("sim.sed=3", ["sim.sed", "'seed'"]),
    ("imu.rate_hz=5000", ["imu.rate_hz", "100 to 1000"]),
    ("imu.rate_hz=50", ["imu.rate_hz", "100 to 1000"]),
    ("table.max_rate_deg_s=-1", ["table.max_rate_deg_s", "0.001 to 1000"]),
    ("sim.scenario=paperr", ["sim.scenario", "'paper'", "'realistic'", "did you mean"]),
    ("sim.atitude.heading_deg=1", ["[sim.atitude]", "sim.attitude"]),
    ("imu.protocol=kvh175", ["imu.protocol", "'kvh1750'"]),
    ("sim.seed=1.5", ["sim.seed", "integer"]),
    ("sim.seed=true", ["sim.seed", "integer"]),
    ("site.latitude_deg=\"north\"", ["site.latitude_deg", "number"]),
    ("site.latitude_deg=true", ["site.latitude_deg", "number"]),
    ("imu.port=3", ["imu.port", "string"]),
    ("sim.imu_errors.accel_bias_ug=[1, 2]", ["sim.imu_errors.accel_bias_ug", "3 numbers"]),
    ("sim.imu_errors.gyro_misalignment_arcsec={xq=1}",
     ["gyro_misalignment_arcsec.xq", "xy"]),
    ("procedure.spin-check.turn_dg=3", ["procedure.spin-check.turn_dg", "'turn_deg'"]),
    ("procedure.spin-check.repeats=0", ["procedure.spin-check.repeats", "1 to 1000"]),
    ("procedure.spin_check.repeats=2", ["[procedure.spin_check]", "'procedure.spin-check'"]),
    ("sim.noise.arw=1", ["sim.noise.arw", "'gyro_arw_deg_rt_h'"]),
    ("seed", ["section.key=value"]),
    # issue 11 item 8: NaN or reversed travel, and sensor errors beyond sensible sizes
    ("table.inner_travel_deg=[nan, 10]", ["table.inner_travel_deg[0]", "finite"]),
    ("table.outer_travel_deg=[95, -95]", ["table.outer_travel_deg", "lo < hi"]),
    ("table.outer_travel_deg=[5]", ["table.outer_travel_deg", "[lo, hi]"]),
    ("sim.imu_errors.gyro_drift_deg_h=[1000, 0, 0]", ["sim.imu_errors.gyro_drift_deg_h.x",
                                                       "-100 to 100"]),
    ("sim.imu_errors.accel_bias_ug={z=2e5}",
     ["sim.imu_errors.accel_bias_ug.z", "-100000 to 100000"]),
    ("sim.imu_errors.gyro_scale_factor_ppm=[0, 5e4, 0]",
     ["sim.imu_errors.gyro_scale_factor_ppm.y", "-10000 to 10000"]),
    ("sim.imu_errors.gyro_misalignment_arcsec.zx=7200",
     ["sim.imu_errors.gyro_misalignment_arcsec.zx", "-3600 to 3600"]),
    ("sim.imu_errors.accel_misalignment_arcsec=[1, 2, nan]",
     ["sim.imu_errors.accel_misalignment_arcsec.zy", "finite"]),
    # cross-key and value rules, checked at load like the ranges
    ("procedure.self-calibration.fine_turns=7", ["fine_turns", "even"]),
    ("procedure.self-calibration.coarse_s=400",
     ["procedure.self-calibration.coarse_s = 400", "calibration_s = 350"]),
    ("procedure.rotation-alignment.zero_velocity_sigma_mps=-0.5",
     ["procedure.rotation-alignment.zero_velocity_sigma_mps", "-1 (auto)"]),
    ("procedure.calibration-19pos.zero_velocity_sigma_mps=0",
     ["procedure.calibration-19pos.zero_velocity_sigma_mps = 0.0", "-1 (auto)"]),
    ("procedure.nav-trial.alignment=result-dir", ["procedure.nav-trial.alignment_dir"]),
    ("sim.disturbance.vibration_band_hz=[2, 150]", ["vibration_band_hz", "half imu.rate_hz"]),
    ("sim.disturbance.vibration_band_hz=[20, 2]", ["vibration_band_hz", "low < high"]),
    ("sim.noise.bias_tau_s=0", ["sim.noise.bias_tau_s", "more than 0"]),
])
def test_bad_keys_and_values_name_the_key(item, words):
    with pytest.raises(ConfigError) as info:
        settings.load_config(sets=[item])
    msg = str(info.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)
    assert info.value.exit_code == EXIT_USAGE


def _numeric_keys(model: type[BaseModel], prefix: str = "") -> list[tuple[str, str]]:
    """(dotted key, a TOML value with a nan in it) for every numeric key of the schema."""
    out = []
    for field, info in model.model_fields.items():
        name = f"{prefix}{info.alias or field}"
        bare, _ = unwrap(info.annotation)
        if isinstance(bare, type) and issubclass(bare, Components3):
            out.append((name, "[" + ", ".join(["nan"] * len(bare.model_fields)) + "]"))
        elif isinstance(bare, type) and issubclass(bare, BaseModel):
            out += _numeric_keys(bare, name + ".")
        elif bare in (int, float):
            out.append((name, "nan"))
        elif typing.get_origin(bare) is list:
            out.append((name, "[-inf, inf]" if "travel" in name or "band" in name
                        else "[0, inf, 0]"))
    return out


@pytest.mark.parametrize("name, text", _numeric_keys(Settings))
def test_nan_or_inf_is_refused_for_every_numeric_key(name, text):
    with pytest.raises(ConfigError) as info:
        settings.load_config(sets=[f"{name}={text}"])
    msg = str(info.value)
    assert name in msg and ("finite" in msg or "integer" in msg), msg


def test_typo_in_a_file_names_file_and_key(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[table]\nmax_rate_deg = 20\n")
    with pytest.raises(ConfigError, match=r"c\.toml.*table\.max_rate_deg.*'max_rate_deg_s'"):
        settings.load_config(f)
    f.write_text("[tabel]\nport = 'x'\n")
    with pytest.raises(ConfigError, match=r"\[tabel\].*'table'"):
        settings.load_config(f)
    f.write_text("seed = 3\n")
    with pytest.raises(ConfigError, match=r"'seed' is outside any section"):
        settings.load_config(f)
    f.write_text("[table\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        settings.load_config(f)
    f.write_bytes(b"\xff\xfe[site]\n")
    with pytest.raises(ConfigError, match="not UTF-8"):
        settings.load_config(f)
    with pytest.raises(ConfigError, match="is a directory"):
        settings.load_config(tmp_path)
    with pytest.raises(ConfigError, match="does not exist"):
        settings.load_config(tmp_path / "missing.toml")


def test_written_config_reads_back_identical(tmp_path):
    cfg = settings.load_config(sets=["sim.seed=5", "table.inner_travel_deg=[-10, 370]",
                                   "imu.port='socket://127.0.0.1:1'", "sim.scenario=lab",
                                   "site.latitude_deg=0.30000000000000004",
                                   "sim.noise.gyro_quantum_rad=5e-324"])
    path = tmp_path / "config.toml"
    settings.write_config(cfg, path)
    text = path.read_text()
    assert "[sim.imu_errors]" in text and "[procedure.spin-check]" in text
    assert tomllib.loads(text) == cfg
    # the written file is itself a valid config giving the same resolution, as a new run
    # and as a recorded one (bench replay)
    assert settings.load_config(path) == cfg
    again = settings.load_recorded(path)
    assert again == cfg and again.settings == cfg.settings
    assert again.settings.site.latitude_deg == 0.1 + 0.2


def test_recorded_hardware_config_gets_no_scenario_underneath(tmp_path):
    """A hardware run has no [sim.noise]: its replay must not gain the paper scenario's,
    or the alignment filter's "auto" noise would differ from the run's."""
    cfg = settings.load_config(sim=False)
    assert "noise" not in cfg["sim"] and "disturbance" not in cfg["sim"]
    path = tmp_path / "config.toml"
    settings.write_config(cfg, path)
    assert settings.load_recorded(path).settings.sim.noise is None
    from procedures.chain_settings import HARDWARE_DEFAULTS, chain_settings

    st = chain_settings(settings.load_recorded(path), "self-calibration")
    assert st.gyro_arw_deg_rt_h == HARDWARE_DEFAULTS["gyro_arw_deg_rt_h"]
    path.write_text("")
    with pytest.raises(ConfigError, match="empty"):
        settings.load_recorded(path)


def test_settings_are_frozen():
    s = settings.load_config().settings
    with pytest.raises(ValidationError):
        s.site.latitude_deg = 10.0


def test_loaded_settings_reach_procedures_and_drivers_without_a_second_check(monkeypatch):
    """Validated once: with a loaded Config, no procedure or the simulator validates."""
    from drivers.sim.scenario import SimSettings
    from procedures import registry

    cfg = settings.load_config(sets=["sim.scenario=disturbed",
                                   "procedure.calibration-19pos.compare_with=none"])

    def refuse(*args, **kwargs):
        raise AssertionError("validated again")

    monkeypatch.setattr(Settings, "model_validate", refuse)
    for name in ("self-calibration", "rotation-alignment", "nav-trial",
                 "calibration-19pos", "spin-check"):
        module = registry.get(name)
        module.build_path(cfg)
        module.make_chain(cfg)
    assert SimSettings.from_config(cfg).quadrature_nodes == 4


# --- one test per disagreement between the former copies ---------------------------

def test_latitude_range_is_one_for_config_and_simulator():
    from drivers.sim.scenario import SimSettings

    for source in (lambda lat: settings.load_config(sets=[f"site.latitude_deg={lat}"]),
                   lambda lat: SimSettings.from_config({"site": {"latitude_deg": lat}})):
        source(89.9)
        source(-89.9)
        with pytest.raises(ConfigError, match="site.latitude_deg.*-89.9 to 89.9"):
            source(89.95)


def test_height_range_is_one_for_config_and_simulator():
    from drivers.sim.scenario import SimSettings

    assert settings.load_config(sets=["site.height_m=-800"]).settings.site.height_m == -800
    assert SimSettings.from_config({"site": {"height_m": -800}}).height_m == -800
    for source in (lambda: settings.load_config(sets=["site.height_m=-1001"]),
                   lambda: SimSettings.from_config({"site": {"height_m": -1001}})):
        with pytest.raises(ConfigError, match="site.height_m.*-1000 to 10000"):
            source()


def test_quadrature_nodes_default_is_the_default_scenario_s():
    from drivers.sim.scenario import SimSettings

    assert Settings().sim.quadrature_nodes == 3
    assert SimSettings.from_config({}).quadrature_nodes == 3          # paper
    assert SimSettings.from_config({"sim": {"scenario": "realistic"}}).quadrature_nodes == 3
    assert SimSettings.from_config({"sim": {"scenario": "disturbed"}}).quadrature_nodes == 4
    with pytest.raises(ConfigError, match="sim.quadrature_nodes.*2 to 8"):
        settings.load_config(sets=["sim.quadrature_nodes=9"])


def test_imu_rate_range_is_one_for_config_and_chain():
    from procedures import self_calibration

    # the chain takes the config's range, 100-1000 Hz
    chain = self_calibration.make_chain(settings.load_config(sets=["imu.rate_hz=1000"]))
    assert chain.rate_hz == 1000.0
    with pytest.raises(ConfigError, match="imu.rate_hz.*100 to 1000"):
        self_calibration.make_chain({"imu": {"rate_hz": 50}})


def test_every_procedure_reads_the_site_from_the_settings():
    """The site once: no procedure has a latitude of its own to fall back on."""
    from procedures import calibration_19pos, nav_trial, self_calibration

    cfg = settings.load_config(sets=["site.latitude_deg=-33.5", "site.longitude_deg=18.25",
                                   "site.height_m=120", "procedure.calibration-19pos."
                                   "compare_with=none"])
    lat, lon = math.radians(-33.5), math.radians(18.25)
    chain = self_calibration.make_chain(cfg)
    assert (chain.lat_rad, chain.lon_rad, chain.height_m) == (lat, lon, 120.0)
    assert nav_trial.site_position(cfg) == pytest.approx((lat, lon, 120.0), abs=1e-15)
    f = calibration_19pos.make_chain(cfg).filter
    assert (f.lat, f.lon, f.h) == pytest.approx((lat, lon, 120.0), abs=1e-15)
    from drivers.sim.scenario import SimSettings

    s = SimSettings.from_config(cfg)
    assert (s.latitude_deg, s.longitude_deg, s.height_m) == (-33.5, 18.25, 120.0)
    sources = [p for d in ("bench", "drivers", "procedures") for p in (ROOT / d).rglob("*")
               if p.suffix in (".py", ".toml") and "nav" not in p.parts
               and p.name != "observability.py"]
    holders = sorted(str(p.relative_to(ROOT)) for p in sources if "39.9" in p.read_text())
    assert holders == ["bench/settings/sections.py"]


def test_filter_noise_keys_have_one_spelling():
    """gyro_arw_deg_rt_h / accel_vrw_ug_rt_hz / zero_velocity_sigma_mps in every
    procedure; the old calibration-19pos names are refused with the new one named."""
    from bench.settings.procedures import Calibration19Pos, SelfCalibration

    for key in ("gyro_arw_deg_rt_h", "accel_vrw_ug_rt_hz", "zero_velocity_sigma_mps"):
        assert key in Calibration19Pos.model_fields and key in SelfCalibration.model_fields
    for old, new in (("arw_deg_rth", "gyro_arw_deg_rt_h"), ("vrw_ug_rhz", "accel_vrw_ug_rt_hz"),
                     ("zupt_sigma_mps", "zero_velocity_sigma_mps")):
        with pytest.raises(ConfigError, match=f"calibration-19pos.{old}.*'{new}'"):
            settings.load_config(sets=[f"procedure.calibration-19pos.{old}=1"])
    from procedures import calibration_19pos

    cfg = settings.load_config(sets=["procedure.calibration-19pos.gyro_arw_deg_rt_h=0.002",
                                   "procedure.calibration-19pos.compare_with=none"])
    assert calibration_19pos.make_chain(cfg).filter.noise.arw_deg_rt_h == 0.002


def test_rules_between_keys_hold_for_the_whole_not_each_layer():
    """--set calibration_s=150 before --set coarse_s=129 is fine; the end state counts."""
    s = settings.load_config(sets=["procedure.self-calibration.calibration_s=150",
                                 "procedure.self-calibration.coarse_s=129.3"]).settings
    assert s.procedure.self_calibration.coarse_s == 129.3
    with pytest.raises(ConfigError, match="config key procedure.self-calibration.coarse_s"):
        settings.load_config(sets=["procedure.self-calibration.calibration_s=150",
                                 "procedure.self-calibration.fine_turns=2"])


def test_bad_settings_are_refused_at_load_not_at_path_building():
    """Settings refused at load, before any path or chain is built."""
    for item, key in (("procedure.rotation-alignment.turns=7", "turns"),
                      ("procedure.self-calibration.initial_dwell_s=0", "initial_dwell_s"),
                      ("procedure.nav-trial.alignment=result-dir", "alignment_dir"),
                      ("procedure.spin-check.rate_deg_s=nan", "rate_deg_s")):
        with pytest.raises(ConfigError, match=key):
            settings.load_config(sets=[item])


def test_docs_config_md_is_generated_from_the_schema():
    """docs/config.md is `python -m bench.settings.reference`: keep them equal."""
    text = (ROOT / "docs" / "config.md").read_text(encoding="utf-8")
    assert text == reference_markdown(), \
        "docs/config.md is stale: python -m bench.settings.reference > docs/config.md"
    for section in ("[site]", "[sim.imu_errors]", "[sim.faults]", "[procedure.nav-trial]"):
        assert f"## {section}" in text
    assert "| `latitude_deg` | number | deg | `39.9` | -89.9 .. 89.9 |" in text


def test_19_position_zero_velocity_noise_is_the_velocity_of_the_base():
    """calibration-19pos "auto": the rms velocity the base gives the IMU in a dwell. The
    disturbed base: 1 mm/s of vibration and the sway (0.3, 0.2, 0.1 deg at 7, 9, 12 s)
    at 0.3 m, v = amplitude * 2 pi / period * lever, rms = v / sqrt(2) per axis. A
    motionless simulated base gives the floor; hardware with no survey a lab bench's
    2 mm/s; a value given is kept."""
    from procedures import calibration_19pos

    def sigma(sim: bool = True, *sets: str) -> float:
        cfg = settings.load_config(sets=list(sets), sim=sim)
        return calibration_19pos.settings(cfg)["zero_velocity_sigma_mps"]

    sway = [math.radians(a) * 2.0 * math.pi / t * 0.3 / math.sqrt(2.0)
            for a, t in ((0.3, 7.0), (0.2, 9.0), (0.1, 12.0))]
    disturbed = math.sqrt(1e-3 ** 2 + sum(v * v for v in sway))
    assert sigma(True, "sim.scenario=disturbed") == pytest.approx(disturbed, rel=1e-12)
    assert 1.5e-3 < disturbed < 1.53e-3
    assert sigma(True, "sim.scenario=realistic") == calibration_19pos.ZERO_VELOCITY_FLOOR_MPS
    assert sigma(False) == 0.002
    assert sigma(True, "sim.scenario=disturbed",
                 "procedure.calibration-19pos.zero_velocity_sigma_mps=0.003") == 0.003

