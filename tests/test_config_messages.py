"""How the settings' one-line errors read: an integer range in full, and an error between
keys told without a layer's name (bench/settings/errors.py, load.py)."""

from __future__ import annotations

import pytest

from bench import settings
from bench.errors import ConfigError


def test_an_integer_range_is_written_in_full():
    with pytest.raises(ConfigError, match=r"sim\.seed = 1e\+23 is out of range: expected 0 to "
                                          r"9223372036854775807$"):
        settings.load_config(None, ["sim.seed=1e23"], sim=True)
    with pytest.raises(ConfigError, match=r"expected 1200 to 16000000$"):
        settings.load_config(None, ["imu.baudrate=5"], sim=True)


def test_an_error_between_keys_blames_no_layer_given_after_them():
    """A fault drill on the direct transport names both keys; --seed, given last, is not
    its origin (a campaign case passes its seed last)."""
    with pytest.raises(ConfigError) as caught:
        settings.load_config(None, ["sim.faults.imu_silence_at_s=4", "sim.transport=direct"],
                             seed=3, sim=True)
    text = str(caught.value)
    assert text.startswith("config key sim.faults.imu_silence_at_s = 4.0: ") and \
        'expected sim.transport = "wire"' in text, text


@pytest.mark.parametrize("speed", [1e-9, 0.001])
def test_a_pace_that_would_never_end_is_refused(speed):
    with pytest.raises(ConfigError, match=r"speed = .*: expected 0 \(as fast as the host "
                                          r"allows\) or at least 0\.01"):
        settings.load_config(None, [f"sim.speed={speed}"], sim=True)
    assert settings.load_config(None, ["sim.speed=0.01"], sim=True).settings.sim.speed == 0.01
