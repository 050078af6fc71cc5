"""benchmarks/heading_bound.py: each "no X" variant really removes X from the filter's
noise model (the filter reads the typed settings, so the variant must be loaded, not a
dict edited after loading)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from bench.settings import load_config
from procedures.chain_settings import chain_settings

_SPEC = importlib.util.spec_from_file_location(
    "heading_bound", Path(__file__).resolve().parents[1] / "benchmarks" / "heading_bound.py")
assert _SPEC is not None and _SPEC.loader is not None
heading_bound = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(heading_bound)


def test_noise_variants_reach_the_filter_settings() -> None:
    base = chain_settings(load_config(sim=True, sets=["sim.scenario=realistic"]),
                          "self-calibration")
    no_arw = chain_settings(heading_bound._noise("realistic", gyro_arw_deg_rt_h=0.0),
                            "self-calibration")
    no_abi = chain_settings(heading_bound._noise("realistic", accel_bias_instability_ug=0.0),
                            "self-calibration")
    assert base.gyro_arw_deg_rt_h > 1e-4
    assert no_arw.gyro_arw_deg_rt_h <= 1e-5  # the floor of the AUTO noise model
    assert no_arw.accel_bias_rw_ug_rt_s == base.accel_bias_rw_ug_rt_s
    assert base.accel_bias_rw_ug_rt_s > 0.1
    assert no_abi.accel_bias_rw_ug_rt_s <= 1e-3
    assert no_abi.gyro_arw_deg_rt_h == base.gyro_arw_deg_rt_h
