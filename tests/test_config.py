"""Config: defaults, layering, validation messages, and the written config.toml."""

from __future__ import annotations

import pytest
import tomllib

from bench import config
from bench.errors import EXIT_USAGE, ConfigError


def test_every_key_has_a_default_matching_cli_md():
    cfg = config.load_config()
    # values printed in cli.md's example config
    assert cfg["site"] == {"latitude_deg": 39.9, "longitude_deg": 116.4, "height_m": 50.0}
    assert cfg["imu"]["protocol"] == "kvh1750" and cfg["imu"]["rate_hz"] == 200
    assert cfg["imu"]["baudrate"] == 921600
    assert cfg["table"]["protocol"] == "scpi-table"
    assert cfg["table"]["max_rate_deg_s"] == 30 and cfg["table"]["max_accel_deg_s2"] == 30
    assert cfg["nav"] == {"duration_s": 11880.0, "scheme": "improved"}
    assert cfg["sim"]["scenario"] == "paper" and cfg["sim"]["transport"] == "wire"
    assert cfg["sim"]["attitude"] == {"heading_deg": 1.0, "pitch_deg": 0.5, "roll_deg": 0.2}


def test_file_then_set_then_seed_override_in_order(tmp_path):
    f = tmp_path / "bench.toml"
    f.write_text("[sim]\nseed = 7\n[imu]\nrate_hz = 500\n[sim.imu_errors]\n"
                 "gyro_misalignment_arcsec = { xy = 1 }\n")
    cfg = config.load_config(f, ["imu.rate_hz=1000", "sim.attitude.roll_deg=0.3",
                                 "sim.imu_errors.gyro_misalignment_arcsec.zy=-2"], speed=2)
    assert cfg["sim"]["seed"] == 7
    assert cfg["imu"]["rate_hz"] == 1000
    assert cfg["sim"]["attitude"]["roll_deg"] == 0.3
    assert cfg["sim"]["speed"] == 2.0
    # a table given in the file replaces the default; a --set component keeps the rest
    assert cfg["sim"]["imu_errors"]["gyro_misalignment_arcsec"] == {
        "xy": 1.0, "xz": 0.0, "yx": 0.0, "yz": 0.0, "zx": 0.0, "zy": -2.0}
    assert config.load_config(f, seed=11)["sim"]["seed"] == 11


def test_vectors_accept_list_or_named_components():
    a = config.load_config(sets=["sim.imu_errors.accel_bias_ug=[1, 2, 3]"])
    b = config.load_config(sets=["sim.imu_errors.accel_bias_ug={x=1, y=2, z=3}"])
    assert a["sim"]["imu_errors"]["accel_bias_ug"] == [1.0, 2.0, 3.0]
    assert b["sim"]["imu_errors"]["accel_bias_ug"] == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("item, words", [
    ("sim.sed=3", ["sim.sed", "'seed'"]),
    ("imu.rate_hz=5000", ["imu.rate_hz", "100", "1000"]),
    ("imu.rate_hz=50", ["imu.rate_hz", "100 to 1000"]),
    ("table.max_rate_deg_s=-1", ["table.max_rate_deg_s"]),
    ("sim.scenario=paperr", ["sim.scenario", "'paper'", "'realistic'"]),
    ("sim.atitude.heading_deg=1", ["[sim.atitude]", "sim.attitude"]),
    ("imu.protocol=kvh175", ["imu.protocol", "'kvh1750'"]),
    ("sim.seed=1.5", ["sim.seed", "integer"]),
    ("site.latitude_deg=\"north\"", ["site.latitude_deg", "number"]),
    ("sim.imu_errors.accel_bias_ug=[1, 2]", ["sim.imu_errors.accel_bias_ug", "3 numbers"]),
    ("sim.imu_errors.gyro_misalignment_arcsec={xq=1}",
     ["gyro_misalignment_arcsec.xq", "xy"]),
    ("procedure.spin-check.turn_dg=3", ["procedure.spin-check.turn_dg", "'turn_deg'"]),
    ("procedure.spin-check.repeats=0", ["procedure.spin-check.repeats", "1 to 1000"]),
    ("seed", ["section.key=value"]),
])
def test_bad_keys_and_values_name_the_key(item, words):
    with pytest.raises(ConfigError) as info:
        config.load_config(sets=[item])
    msg = str(info.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)
    assert info.value.exit_code == EXIT_USAGE


def test_typo_in_a_file_names_file_and_key(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[table]\nmax_rate_deg = 20\n")
    with pytest.raises(ConfigError, match=r"c\.toml.*table\.max_rate_deg.*'max_rate_deg_s'"):
        config.load_config(f)
    f.write_text("[tabel]\nport = 'x'\n")
    with pytest.raises(ConfigError, match=r"\[tabel\].*'table'"):
        config.load_config(f)
    f.write_text("[table\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        config.load_config(f)
    with pytest.raises(ConfigError, match="does not exist"):
        config.load_config(tmp_path / "missing.toml")


def test_written_config_reads_back_identical(tmp_path):
    cfg = config.load_config(sets=["sim.seed=5", "table.inner_travel_deg=[-10, 370]",
                                   "imu.port='socket://127.0.0.1:1'"])
    path = tmp_path / "config.toml"
    config.write_config(cfg, path)
    text = path.read_text()
    assert "[sim.imu_errors]" in text and "[procedure.spin-check]" in text
    assert tomllib.loads(text) == cfg
    # and the written file is itself a valid config giving the same resolution
    assert config.load_config(path) == cfg
