"""The bring-up of simulated hardware (``--sim``), as a context manager.

``SimHardware`` builds one World from the config and, by default, serves it through the
wire-level emulators: the IMU (kvh1750/stim300 on loopback TCP or a pty,
``sim.imu_link``; can-imu on a CAN bus) and the table (scpi-table on loopback TCP,
cia402 on a CAN bus). Then it opens the real drivers on those endpoints, exactly as on a
lab bench.
The World and both emulators run in a device process of their own
(bench/hardware/device_process.py: off the runner's GIL; CAN devices on a link,
drivers/can_link.py); in a Dask worker (a daemonic process) or off the main thread they
run in threads here, CAN devices on python-can virtual buses.
``sim.transport = "direct"`` uses the in-process DirectImu/DirectTable (no wire).
A wire run also gets a lockstep ``HostClock`` (drivers/sim/lockstep.py), ``hw.host_clock``,
which the runner advances as it processes samples: the world runs a fixed lead ahead of
the host and table commands act at a time that depends only on what the host processed,
so the same seed and config give the same bytes. Real hardware has none (None).
Fault knobs of the emulators come from ``[sim.faults]`` (world time = IMU time, s).
Teardown closes drivers first, then emulators, each even if another fails.
"""

from __future__ import annotations

import itertools
from typing import TYPE_CHECKING, Any

import numpy as np

from bench.errors import ConfigError
from bench.hardware.base import Bringup, log
from drivers.table.base import Turntable

if TYPE_CHECKING:
    from bench.settings import Settings

# virtual CAN channels are per process: a counter keeps them apart and, unlike a random
# name, gives the same channel name (it is in raw/imu.log) in every run
_CHANNEL_IDS = itertools.count(1)


def _on(value: float) -> float | None:
    return None if value < 0 else float(value)


def tapped_world(settings: Any, tap: Any = None) -> Any:
    """A World that keeps the truth of its recent samples (bench/hardware/truth_tap.py)."""
    from bench.hardware.truth_tap import tapped_world as make

    return make(settings, tap)


class SimHardware(Bringup):
    """One simulated World behind wire-level emulators (or the direct backend)."""

    def __init__(self, settings: Settings, *, raw_sink: Any = None,
                 command_log: Any = None) -> None:
        super().__init__()
        self.settings, self.raw_sink, self.command_log = settings, raw_sink, command_log
        self.imu_server: Any = None
        self.table_server: Any = None
        self.world_settings: Any = None
        self.devices: Any = None  # the device process of a serial + scpi wire run
        self._devices_open = False
        self._tap: Any = None  # its world's truth, in shared memory
        self._bias_times: list[float] = []
        self._bias: dict[float, Any] = {}  # its kept bias states, copied at teardown

    def __enter__(self) -> SimHardware:
        from drivers.sim.scenario import SimSettings

        try:
            self.world_settings = SimSettings.from_config(self.settings)
        except ValueError as exc:
            raise ConfigError(f"simulation settings: {exc}") from None
        try:
            if self.settings.sim.transport == "direct":
                self.world = tapped_world(self.world_settings)
                self._direct()
            else:
                self._wire()
        except BaseException:
            self.__exit__()
            raise
        return self

    def truth_at_imu_time(self, t_s: float) -> dict | None:
        """The truth at IMU time t_s (a sample end). IMU time counts from the first
        sample the driver received; the world slot is offset by the emulator's stream
        start (0 in a lockstep run, where nothing is produced before the host begins;
        free running, the stream starts after the driver's configuration)."""
        return self.truths_at_imu_times(np.array([t_s]))[0]

    def truths_at_imu_times(self, times_s: np.ndarray) -> list[dict | None]:
        """``truth_at_imu_time`` at each of ``times_s``, in one read of the world's ring."""
        slots = self._start_slot() + np.rint(np.asarray(times_s, dtype=float)
                                             * self.world.rate_hz).astype(np.int64) - 1
        if self.devices is None:
            return self.world.truths_at_slots(slots)
        return self._tap.truths_at_slots(slots)  # shared with the device process

    def _start_slot(self) -> int:
        """The world slot of the stream's first sample."""
        if self.host_clock is not None:
            return int(self.host_clock.stream_start_slot())
        if self.imu_server is not None:
            return int(getattr(self.imu_server.injected, "stream_start_slot", 0) or 0)
        return 0

    def _slot(self, t_s: float) -> int:
        """The world slot count at IMU time t_s (a sample end)."""
        return self._start_slot() + int(round(t_s * self.world.rate_hz))

    def keep_bias_at_imu_times(self, times_s: tuple[float, ...]) -> None:
        """Keep the world's bias-instability state at these IMU times (asked before the
        stream starts: a stream that starts later is not where it was kept, and the
        truth is then the constant alone)."""
        world_times = [self._slot(t) / self.world.rate_hz for t in times_s]
        self._bias_times.extend(world_times)
        self.world.keep_bias_at(world_times)

    def bias_instability_at_imu_time(self, t_s: float) -> Any:
        """(gyro drift deg/h (3,), accel bias ug (3,)) at IMU time t_s, or None."""
        world_t = self._slot(t_s) / self.world.rate_hz
        if self.devices is not None and not self._devices_open:
            return self._bias.get(world_t)
        return self.world.bias_instability_at(world_t)

    def _direct(self) -> None:
        from drivers.sim.direct import DirectImu, DirectTable

        self.imu = DirectImu(self.world, self.settings.sim.batch_samples)
        self.imu.open()
        self._defer("direct IMU", self.imu.close)
        self.table = LoggedTable(DirectTable(self.world), self.command_log)
        self.table.open()
        self._defer("direct table", self.table.close)
        self.imu_label = "IMU (direct simulation)"

    def _wire(self) -> None:
        ic, tc = self.settings.imu, self.settings.table
        from drivers.sim.lockstep import HostClock

        if _may_fork_devices() and (ic.protocol != "can-imu" and tc.protocol != "cia402"
                                    or _can_links_available()):
            self._wire_process()
            return
        self.world = tapped_world(self.world_settings)
        self.host_clock = HostClock(self.world.rate_hz)
        self.world.attach_host_clock(self.host_clock)
        # the table first: the IMU emulator starts the world's clock when read
        if tc.protocol == "cia402":
            from drivers.sim.table_cia402 import Cia402TableServer

            url = f"can://virtual/bench-table-{next(_CHANNEL_IDS)}"
            self.table_server = Cia402TableServer(self.world, url=url,
                                                  faults=table_faults(self.settings))
            _start(self.table_server)
        else:
            from drivers.sim.table_scpi import ScpiTableServer

            self.table_server = ScpiTableServer(self.world,
                                                faults=table_faults(self.settings))
            _start(self.table_server)
            url = self.table_server.url
        self._defer("table emulator", self.table_server.close)
        self._open_table(tc.protocol, url, tc.timeout_s, self.command_log)

        can = ic.protocol == "can-imu"
        self.imu_server, imu_url = start_imu_emulator(self.world, self.settings, start=not can,
                                                      host_clock=self.host_clock)
        self._defer("IMU emulator", self.imu_server.close)
        self._open_imu(ic.protocol, imu_url, ic.baudrate, ic.rate_hz, self.raw_sink)
        if can:
            # a CAN bus has no flow control: in one process the emulator paces itself on
            # the driver's unread frames, and starts once the driver listens
            self.imu_server.backlog = self.imu
            self.imu_server.start()

    def _wire_process(self) -> None:
        """The world and both emulators in a device process
        (bench/hardware/device_process.py), the drivers here."""
        from bench.hardware.device_process import CONTEXT, DeviceProcess, Remote
        from bench.hardware.truth_tap import TruthRing, keep_slots
        from drivers.sim.lockstep import HostClock
        from drivers.sim.world import World

        ic, tc = self.settings.imu, self.settings.table
        # the world kernel loaded (or compiled) here, once per process: every device
        # process forked from here has it, instead of loading it from numba's cache
        World(self.world_settings).step(0)
        # CAN buses to it, named as on a virtual bus in one process (the name is in
        # raw/imu.log): the table's first
        links = {role: f"bench-{role}-{next(_CHANNEL_IDS)}" for role, can in (
            ("table", tc.protocol == "cia402"), ("imu", ic.protocol == "can-imu")) if can}
        rate_hz = self.world_settings.rate_hz
        self.host_clock = HostClock(rate_hz, context=CONTEXT)
        # the reader is at most a run-ahead and the lead behind the truth being made
        assert self.host_clock.rest_ahead_samples + self.host_clock.lead_samples \
            < keep_slots(rate_hz), "the truth kept must outlast the world's run-ahead"
        self._tap = TruthRing(keep_slots(rate_hz), context=CONTEXT)
        self.devices = DeviceProcess(self.settings, self.world_settings, self.host_clock,
                                     self._tap, links)
        self._devices_open = True
        self._defer("simulated devices", self._close_devices)
        ends = self.devices.endpoints
        self.world = Remote(self.devices, "world", rate_hz=ends["rate_hz"],
                            settings=self.world_settings)
        self.imu_server = Remote(self.devices, "imu", url=ends["imu_url"])
        self.table_server = Remote(self.devices, "table", url=ends["table_url"])
        self._open_table(tc.protocol, ends["table_url"], tc.timeout_s, self.command_log)
        self._open_imu(ic.protocol, ends["imu_url"], ic.baudrate, ic.rate_hz, self.raw_sink)


    def _close_devices(self) -> None:
        """Copy the kept bias states (the processing asks for them after the run; the
        truth is in shared memory), then end the device process."""
        from drivers.errors import DeviceError

        try:
            if self.devices.gone() is None:
                self._bias = {t: self.world.bias_instability_at(t) for t in self._bias_times}
        except DeviceError as exc:
            log.warning("simulated devices: no truth after the run: %s", exc)
        finally:
            self._devices_open = False
            self.devices.close()


def table_faults(settings: Settings) -> Any:
    """The table emulator's fault knobs from ``[sim.faults]``."""
    from drivers.sim.table_common import TableFaults

    faults = settings.sim.faults
    return TableFaults(no_reply_from_s=_on(faults.table_no_reply_at_s),
                       interlock_trip_at_s=_on(faults.interlock_trip_at_s),
                       interlock_trip_axis=faults.interlock_trip_axis)


def _may_fork_devices() -> bool:
    """A device process needs a process that may have children (a Dask worker's is
    daemonic and may not), forked from the main thread (the child's parent-death signal
    follows the thread that forked it). Elsewhere the emulators run in threads here:
    the same bytes, sharing the interpreter lock."""
    import multiprocessing
    import threading

    return (not multiprocessing.current_process().daemon
            and threading.current_thread() is threading.main_thread())


def _can_links_available() -> bool:
    """True when a CAN device can run in the device process (drivers/can_link.py);
    imported only then: python-can is a tenth of a second a serial run does without."""
    from drivers import can_link

    return can_link.available()


class LoggedTable:
    """The direct table with its calls written to the command log (``stop 1`` -> ``OK``),
    so a direct run's table.log reads like a wire run's. Errors are logged, then raised."""

    def __init__(self, table: Any, command_log: Any) -> None:
        self._table, self._log = table, command_log

    # read at once, each read logged (the direct table answers in this thread)
    request_position_rate = Turntable.request_position_rate

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._table, name)
        if not callable(attr) or self._log is None or name in ("open", "close"):
            return attr

        def call(*args: Any) -> Any:
            sent = " ".join([name, *(str(int(a)) if hasattr(a, "value") else f"{a:g}"
                                     if isinstance(a, float) else str(a) for a in args)])
            try:
                out = attr(*args)
            except Exception as exc:
                self._log(sent, f"ERR {exc}")
                raise
            self._log(sent, "OK" if out is None else str(out))
            return out
        return call


def _start(server: Any) -> None:
    start = getattr(server, "start", None)
    if start is not None:
        start()


def start_imu_emulator(world: Any, settings: Settings, start: bool = True,
                       host_clock: Any = None, can_url: str | None = None
                       ) -> tuple[Any, str]:
    """Serve ``world`` as the configured IMU protocol, bounded by ``host_clock`` if
    given (lockstep); return (server, URL). A can-imu IMU on ``can_url``, or on a
    virtual bus of its own."""
    from drivers.sim.imu_emulator import ImuFaults, SerialImuServer

    if TYPE_CHECKING:
        from drivers.sim.can_imu_emulator import CanImuServer

    protocol, sc = settings.imu.protocol, settings.sim
    f = sc.faults
    faults = ImuFaults(corrupt_rate=f.imu_corrupt_rate, silence_at_s=_on(f.imu_silence_at_s),
                       silence_s=f.imu_silence_s, seed=sc.seed,
                       invalid_rate=f.imu_invalid_rate, nan_rate=f.imu_nan_rate,
                       duplicate_rate=f.imu_duplicate_rate)
    speed = sc.speed or None
    server: CanImuServer | SerialImuServer
    if protocol == "can-imu":  # python-can only for a CAN IMU
        from drivers.sim.can_imu_emulator import CanImuServer

        url = can_url or f"can://virtual/bench-imu-{next(_CHANNEL_IDS)}"
        server = CanImuServer(world, url, speed=speed, faults=faults, host_clock=host_clock)
    else:
        tcp = "127.0.0.1:0" if sc.imu_link == "tcp" else None
        server = SerialImuServer(world, protocol, pty=tcp is None, tcp=tcp, speed=speed,
                                 faults=faults, host_clock=host_clock)
    if start:
        server.start()
    return server, server.url
