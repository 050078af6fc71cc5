"""The simulated devices of a wire run in a process of their own.

The World, the IMU emulator (kvh1750/stim300 on loopback TCP or a pty: ``sim.imu_link``;
can-imu on a CAN link) and the table server (scpi-table on loopback TCP, cia402 on a CAN
link) run in a child process forked from the bench, so they do not share the runner's
GIL; the runner's real drivers open the same addresses as in one process. A CAN link
(drivers/can_link.py) is a socket pair made before the fork, one end each.
The lockstep ``HostClock`` is shared (an int64 block and a condition of the fork
context), so the same seed and config give the same bytes. The world's truth is
written to a shared ring (bench/hardware/truth_tap.py); what else the host asks of the
world (the bias states, a test's look at an axis) goes over a pipe, answered by the
child's main thread.

Fork, not spawn: the world kernel and the drivers are already loaded. The child ignores
SIGINT/SIGTERM/SIGHUP (they are the bench's: after a Ctrl-C the runner still stops the table,
which lives here), dies with the bench (PR_SET_PDEATHSIG, and EOF on the pipe), and
exits when told to at teardown. A bring-up error in the child is raised again in the
bench, same type and message; a child that died is a one-line DeviceError.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.util
import os
import signal
import sys
import threading
from typing import Any

from bench.signals import HANDLED
from drivers.errors import DeviceError
from drivers.sim.parent_death import die_with_parent

CONTEXT = multiprocessing.get_context("fork")
START_TIMEOUT_S = 60.0  # a bring-up that does not answer (the world is already loaded)
JOIN_TIMEOUT_S = 5.0


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling as itself, else a RuntimeError with its text."""
    import pickle

    try:
        back = pickle.loads(pickle.dumps(exc))
        if type(back) is type(exc) and str(back) == str(exc):
            return exc
    except Exception:  # noqa: BLE001 - any pickling failure: send the text
        pass
    return RuntimeError(f"{type(exc).__name__}: {exc}")


class _Devices:
    """The child's side: the world and its two servers."""

    def __init__(self, settings: Any, world_settings: Any, clock: Any, tap: Any,
                 links: dict[str, str]) -> None:
        from bench.hardware.simulated import start_imu_emulator, table_faults, tapped_world

        self.world = tapped_world(world_settings, tap)
        self.world.attach_host_clock(clock)
        self.table_server: Any = None
        self.imu_server: Any = None
        try:
            if "table" in links:
                from drivers.sim.table_cia402 import Cia402TableServer

                self.table_server = Cia402TableServer(self.world, url=links["table"],
                                                      faults=table_faults(settings))
            else:
                from drivers.sim.table_scpi import ScpiTableServer

                self.table_server = ScpiTableServer(self.world,
                                                    faults=table_faults(settings))
            self.table_server.start()
            self.imu_server, self.imu_url = start_imu_emulator(
                self.world, settings, host_clock=clock, can_url=links.get("imu"))
        except BaseException:
            self.close()
            raise
        self.targets = {"world": self.world, "imu": self.imu_server,
                        "table": self.table_server}

    def answer(self, request: tuple) -> tuple:
        """("get", target, name) -> ("value", v) or ("method",);
        ("call", target, name, args) -> ("value", result); an error -> ("raise", exc)."""
        try:
            attr = getattr(self.targets[request[1]], request[2])
            if request[0] == "get":
                return ("method",) if callable(attr) else ("value", attr)
            return ("value", attr(*request[3]))
        except Exception as exc:  # noqa: BLE001 - the host raises it again
            return ("raise", _portable(exc))

    def close(self) -> None:
        for server in (self.imu_server, self.table_server):
            if server is not None:
                try:
                    server.close()
                except Exception:  # noqa: BLE001 - close the other one too
                    pass


def _child(conn: Any, parent_end: Any, settings: Any, world_settings: Any,
           clock: Any, tap: Any, parent_pid: int | None,
           links: dict[str, tuple[str, Any, Any]]) -> None:
    """The device process: bring up, report the endpoints, answer until told to stop
    or the bench is gone."""
    urls = {}
    for role, (name, bench_end, device_end) in links.items():  # the device ends are ours
        from drivers import can_link  # python-can: only a CAN device's process needs it

        bench_end.close()
        can_link.adopt(name, device_end)
        urls[role] = f"can://link/{name}"
    for sig in HANDLED:  # the bench's to act on, by stopping the table that lives here
        signal.signal(sig, signal.SIG_IGN)
    signal.set_wakeup_fd(-1)  # the bench's: a signal here must not wake the bench
    if parent_pid is not None:  # forked from the main thread: the death signal holds
        die_with_parent(parent_pid)
    parent_end.close()  # so the bench's end closing is an EOF here
    try:
        devices = _Devices(settings, world_settings, clock, tap, urls)
    except BaseException as exc:  # noqa: BLE001 - any bring-up failure goes to the bench
        conn.send(("raise", _portable(exc)))
        return
    try:
        conn.send(("ready", {"imu_url": devices.imu_url, "table_url": devices.table_server.url,
                             "rate_hz": float(devices.world.rate_hz)}))
        while True:
            try:
                request = conn.recv()
            except (EOFError, OSError):
                break
            if request[0] == "close":
                break
            conn.send(devices.answer(request))
    finally:
        devices.close()


class DeviceProcess:
    """The bench's handle on the device process: start it, ask it, close it."""

    def __init__(self, settings: Any, world_settings: Any, clock: Any, tap: Any,
                 can_links: dict[str, str] | None = None) -> None:
        """Fork the device process (``clock`` and the truth ``tap``: made with CONTEXT,
        shared with it) and wait for its endpoints. ``can_links``: "imu" / "table" -> the
        name of a CAN link to that device (drivers/can_link.py), whose URL is then its
        endpoint."""
        links: dict[str, tuple[str, Any, Any]] = {}
        for role, name in (can_links or {}).items():
            from drivers import can_link  # python-can: only for a CAN device

            links[role] = (name, *can_link.make_link())
        self._conn, child_end = CONTEXT.Pipe()
        self._lock = threading.Lock()
        for stream in (sys.stdout, sys.stderr):  # the child must not flush our buffers
            stream.flush()
        self.process = CONTEXT.Process(
            target=_child, name="bench-sim-devices", daemon=True,
            args=(child_end, self._conn, settings, world_settings, clock, tap,
                  os.getpid() if threading.current_thread() is threading.main_thread()
                  else None, links))
        self.clock = clock
        # at interpreter exit, before multiprocessing waits for its children (this one
        # ignores SIGTERM): end it
        multiprocessing.util.Finalize(self, _end, (self.process, self._conn), exitpriority=10)
        try:  # whatever stops the bring-up (a signal too) ends the child
            try:
                self.process.start()
            finally:
                for name, bench_end, device_end in links.values():
                    device_end.close()
                    can_link.adopt(name, bench_end)
            child_end.close()
            clock.watch_peer(self.gone)
            reply = self._receive(START_TIMEOUT_S)
        except BaseException:
            self.close()
            raise
        if reply[0] == "raise":
            self.close()
            raise reply[1]
        self.endpoints: dict[str, Any] = reply[1]

    def gone(self) -> str | None:
        """Why the device process is not there (None while it runs)."""
        if self.process.is_alive():
            return None
        code = self.process.exitcode
        how = f"killed by signal {-code}" if code is not None and code < 0 \
            else f"exit code {code}"
        return f"simulated devices: their process ended ({how})"

    def _receive(self, timeout_s: float) -> tuple:
        if not self._conn.poll(timeout_s):
            why = self.gone() or f"simulated devices: no answer within {timeout_s:g} s"
            raise DeviceError(why)
        try:
            return self._conn.recv()
        except (EOFError, OSError):
            raise DeviceError(self.gone() or "simulated devices: their pipe closed") from None

    def ask(self, *request: Any) -> Any:
        """One request, its answer; an error in the device process is raised here."""
        with self._lock:
            try:
                self._conn.send(request)
            except OSError:
                raise DeviceError(self.gone() or "simulated devices: their pipe closed") \
                    from None
            reply = self._receive(START_TIMEOUT_S)
        if reply[0] == "raise":
            raise reply[1]
        return reply[1] if reply[0] == "value" else reply

    def close(self) -> None:
        """Tell the child to close its servers and exit; kill it if it does not."""
        with self._lock:
            _end(self.process, self._conn)
        self.clock.peer_ended()


def _end(process: Any, conn: Any) -> None:
    """Tell the child to close its servers and exit; kill it if it does not."""
    try:
        conn.send(("close",))
    except OSError:
        pass
    if process.pid is not None:  # started
        process.join(JOIN_TIMEOUT_S)
        if process.is_alive():
            process.kill()
            process.join(JOIN_TIMEOUT_S)
    conn.close()


class Remote:
    """An object in the device process (``target``: "world", "imu", "table"), seen from
    the bench: attributes are fetched, methods called, over the pipe. ``local`` are
    answered here without asking."""

    def __init__(self, devices: DeviceProcess, target: str, **local: Any) -> None:
        self._devices, self._target, self._local = devices, target, local
        self._methods: set[str] = set()

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        if name in self._local:
            return self._local[name]
        if name not in self._methods:
            got = self._devices.ask("get", self._target, name)
            if got != ("method",):
                return got
            self._methods.add(name)
        return lambda *args: self._devices.ask("call", self._target, name, args)

