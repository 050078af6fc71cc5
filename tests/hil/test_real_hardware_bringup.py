"""The real bring-up (bench/hardware/real.py) in-process: it opens the drivers named in
``[imu]`` and ``[table]`` on their addresses alone (here a kvh1750 emulator on a pty and
the scpi-table on loopback TCP, one World behind both), and closes what it opened on
every way out, also when the second device cannot be opened."""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest

from bench import settings
from bench.hardware import open_hardware
from bench.hardware.real import RealHardware
from bench.nav.earth import gravity_s2
from drivers.errors import DeviceError
from drivers.sim.imu_emulator import SerialImuServer
from drivers.sim.scenario import SimSettings
from drivers.sim.table_scpi import ScpiTableServer
from drivers.sim.world import World
from drivers.table.base import Axis


@pytest.fixture()
def served():
    """A World served as real devices: (IMU pty URL, table socket URL)."""
    world = World(SimSettings.from_config({}))
    table = ScpiTableServer(world).start()
    imu = SerialImuServer(world, "kvh1750", pty=True, speed=1.0)
    imu.start()
    try:
        yield imu.url, table.url
    finally:
        imu.close()
        table.close()


def _free_tcp_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"socket://127.0.0.1:{s.getsockname()[1]}"  # closed again: nobody listens


def test_real_bringup_reads_gravity_and_the_table_then_closes_both(served):
    imu_url, table_url = served
    cfg = settings.load_config(sets=[f"imu.port={imu_url}", f"table.port={table_url}"],
                               sim=False)
    with open_hardware(cfg.settings, sim=False) as hw:
        assert isinstance(hw, RealHardware) and hw.world is None and hw.host_clock is None
        assert hw.truth_at_imu_time(1.0) is None  # a real bench has no truth
        assert hw.imu_label == f"IMU kvh1750 on {imu_url}"
        hw.imu.configure(200.0)
        batches = []
        while sum(len(b) for b in batches) < 100:
            batches.append(hw.imu.read(timeout_s=5.0))
        st = hw.table.status(Axis.INNER)
        imu, table = hw.imu, hw.table
    dv = np.concatenate([b.dv_mps for b in batches])
    # at rest the accelerometers sense the site's normal gravity (WGS-84, 39.9 deg, 50 m);
    # the paper's accelerometer biases and scale factors are below 1e-3 of it
    g = gravity_s2(math.sin(math.radians(39.9)) ** 2, 50.0)
    assert np.linalg.norm(dv.mean(axis=0)) * 200.0 == pytest.approx(g, rel=1e-3)
    assert st.interlock == "Closed" and st.position_deg == pytest.approx(0.0, abs=1e-6)
    assert imu._ser is None and table._port.ser is None  # both ports closed on the way out


def test_real_bringup_closes_the_imu_when_the_table_cannot_be_opened(served):
    imu_url, _ = served
    cfg = settings.load_config(sets=[f"imu.port={imu_url}", f"table.port={_free_tcp_url()}",
                                     "table.timeout_s=0.2"], sim=False)
    hw = RealHardware(cfg.settings)
    with pytest.raises(DeviceError):
        hw.__enter__()
    assert hw.imu is not None and hw.imu._ser is None  # the IMU driver was closed again
    assert hw._closers == []
