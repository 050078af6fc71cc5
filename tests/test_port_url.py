"""A serial port's name that cannot be a port is a usage error in one line, before
pyserial sees it; a well-formed one is left to the opening (drivers/port_url.py)."""

from __future__ import annotations

import pytest

from drivers.errors import DeviceNotFound, UsageError
from drivers.imu.serial_imu import SerialImu
from drivers.port_url import check_port_url
from drivers.table.scpi_port import LinePort


@pytest.mark.parametrize("url, says", [
    ("", "empty"),
    ("   ", "empty"),
    ("foo://bar", "unknown URL scheme 'foo://'"),
    ("socket://garbage", "socket://HOST:PORT with a port of 1 to 65535"),
    ("socket://127.0.0.1:99999", "a port of 1 to 65535"),
    ("socket://127.0.0.1:0", "a port of 1 to 65535"),
    ("socket://:5000", "socket://HOST:PORT"),
    ("rfc2217://host", "rfc2217://HOST:PORT"),
    ("socket://127.0.0.1:5000?bogus=1", "unknown option 'bogus'; socket:// takes logging"),
])
def test_a_name_that_cannot_be_a_port_is_a_usage_error(url, says):
    with pytest.raises(UsageError) as caught:
        check_port_url(url, "IMU port")
    text = str(caught.value)
    assert says in text and "IMU port" in text and "\n" not in text


@pytest.mark.parametrize("url", ["/dev/ttyUSB0", "COM3", "loop://", "socket://127.0.0.1:9888",
                                 "socket://localhost:1?logging=debug",
                                 "rfc2217://10.0.0.5:4001?poll_modem&timeout=3",
                                 "spy:///dev/ttyUSB0"])
def test_a_well_formed_name_passes(url):
    check_port_url(url, "IMU port")


def test_both_serial_drivers_check_before_opening():
    with pytest.raises(UsageError, match="IMU port 'socket://garbage'"):
        SerialImu("socket://garbage", "kvh1750").open()
    with pytest.raises(UsageError, match="table port 'socket://127.0.0.1:99999'"):
        LinePort("socket://127.0.0.1:99999", 115200, 1.0, 1.0).open()
    with pytest.raises(DeviceNotFound):  # well formed, nothing there: the device's fault
        SerialImu("/dev/ttyNOPE9", "kvh1750").open()
