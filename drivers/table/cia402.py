"""``cia402`` driver: each table axis is a CiA 402 drive on CANopen (axis 1 inner = node 1,
axis 2 outer = node 2), driven with the ``canopen`` package's ``BaseNode402`` over any
python-can interface (``can://virtual/bench``, ``can://socketcan/can0``, across processes
``can://udp_multicast/<group>``), opened by ``drivers.can_bus.open_bus``.

Position moves use profile position mode (0x6060 = 1): target 0x607A, profile velocity
0x6081, acceleration / deceleration 0x6083 / 0x6084, then a new set-point in the
controlword. Rate demands use profile velocity mode (0x6060 = 3, target 0x60FF).
Every SDO has the driver's timeout: a silent drive raises DeviceTimeout; an SDO abort
becomes a TableError (codes in docs/table-protocols.md).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import wait as wait_futures
from contextlib import contextmanager

import can
import canopen
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError, SdoCommunicationError, SdoVariable

from drivers.can_bus import NOTIFIER_POLL_S, open_bus, parse_can_url
from drivers.errors import (
    DeviceError,
    DeviceTimeout,
    ProtocolError,
    TableError,
    UsageError,
    refusal,
)
from drivers.replies import SimLink
from drivers.table import cia402_od as odx
from drivers.table.base import Axis, AxisLimits, AxisStatus, CommandLog, Turntable
from drivers.table.cia402_link import LinkedNode402, LinkedSdoClient
from drivers.table.cia402_watchdog import HostWatchdog, check_watchdog_s

# BaseNode402 warns on every statusword read that has no TPDO; we poll by SDO on purpose.
logging.getLogger("canopen.profiles.p402").setLevel(logging.ERROR)
# canopen logs each SDO timeout it aborts; the driver raises DeviceTimeout for it instead.
logging.getLogger("canopen.sdo.client").setLevel(logging.CRITICAL)

CW_ENABLED = 0x000F  # "enable operation" command


# SDO abort codes as the table's refusal codes (wire-protocols.md): a value out of range
# (also too high / too low) a limit, a wrong device state an interlock, a latched fault 5
_REFUSAL_OF_ABORT = {odx.ABORT_VALUE_RANGE: 4, 0x06090031: 4, 0x06090032: 4,
                     odx.ABORT_DEVICE_STATE: 3, odx.ABORT_FAULT_LATCHED: 5}


def _abort_error(message: str, code: int) -> TableError:
    return refusal(message, _REFUSAL_OF_ABORT.get(code))


class _HelperFlag(threading.local):
    """True on the helper thread while it makes the monitoring reads; then the present
    they were asked at (a lockstep slot, to drives that take pins) and the IMU time
    their log entries carry."""

    active = False
    slot: int | None = None
    at_s: float | None = None


class Cia402Table(Turntable):
    """Driver for two CiA 402 axis drives on a CAN bus."""

    protocol = "cia402"

    def __init__(self, url: str, node_ids: Sequence[int] = (1, 2), timeout_s: float = 1.0,
                 command_log: CommandLog | None = None,
                 sim_link: SimLink | None = None, watchdog_s: float = 0.0) -> None:
        if not timeout_s > 0:
            raise UsageError(f"table timeout_s must be positive, got {timeout_s}")
        if len(node_ids) != 2:
            raise UsageError(f"cia402 table needs two node ids (inner, outer), got {node_ids}")
        self.url = url
        self.interface, self.channel = parse_can_url(url)
        self.node_ids = tuple(int(n) for n in node_ids)
        self.timeout_s = float(timeout_s)
        self.command_log = command_log
        self.sim_link = sim_link  # simulation: replies wait on the device (drivers/replies.py)
        self.watchdog_s = check_watchdog_s(watchdog_s)  # the drives stop on host loss
        self._watchdog: HostWatchdog | None = None
        self._net: canopen.Network | None = None
        self._nodes: dict[Axis, BaseNode402] = {}
        self._mode: dict[Axis, int] = {}
        # monitoring reads on a helper thread (request_position_rate), in order: one at a
        # time, or readings_in_flight to drives that act on a request when it was asked
        self._helper: ThreadPoolExecutor | None = None
        self._in_flight: list[tuple[Future, int | None]] = []  # (job, its slot)
        self._on_helper = _HelperFlag()
        self._pins = False
        self._jobs_lock = threading.Lock()

    # -- connection -------------------------------------------------------------------
    def open(self) -> None:
        if self._net is not None:
            return
        net = canopen.Network(open_bus(self.url))
        net.NOTIFIER_CYCLE = NOTIFIER_POLL_S
        net.connect()
        self._net = net
        try:
            for axis, node_id in zip((Axis.INNER, Axis.OUTER), self.node_ids):
                od = odx.make_object_dictionary(node_id)
                node = (BaseNode402(node_id, od) if self.sim_link is None
                        else LinkedNode402(node_id, od, self.sim_link))
                node.sdo.RESPONSE_TIMEOUT = self.timeout_s
                node.sdo.MAX_RETRIES = 1  # canopen counts the first try: one attempt
                net.add_node(node)
                self._nodes[axis] = node
            self._pins = self.sim_link is not None and self.sim_link.pins_commands("table")
            self._allow_readings(self._pins)
            for node in self._nodes.values():
                if self._pins and isinstance(node.sdo, LinkedSdoClient):
                    node.sdo.pinned = self._request_slot
            for axis, node in self._nodes.items():
                node.nmt.state = "OPERATIONAL"
                self._log(f"node {node.id} NMT start", "SENT")
                device_type = self._read(axis, odx.DEVICE_TYPE)
                if device_type & 0xFFFF != 402:
                    raise ProtocolError(f"node {node.id} on '{self.url}' is not a CiA 402 drive "
                                        f"(device type 0x{device_type:08X})")
            self._watchdog = HostWatchdog(net, self._write, self.watchdog_s)
            self._watchdog.arm(self._nodes)
        except BaseException:
            self.close()
            raise

    def fall_silent(self) -> None:
        assert self._watchdog is not None, "open the driver first"
        self._watchdog.fall_silent()

    def close(self) -> None:
        self._settle()
        if self._watchdog is not None:
            self._watchdog.disarm()
            self._watchdog = None
        if self._helper is not None:
            self._helper.shutdown(wait=True)
            self._helper = None
        if self._net is not None:
            try:
                self._net.disconnect()
            finally:
                self._net = None
                self._nodes.clear()
                self._mode.clear()

    # -- SDO with timeouts, logging and error mapping ---------------------------------
    def _request_slot(self) -> int | None:
        """Where an SDO request going out now acts: a monitoring read at the present it
        was asked at, anything else at the present (None)."""
        return self._on_helper.slot if self._on_helper.active else None

    def _node(self, axis: Axis) -> BaseNode402:
        if self._in_flight and not self._on_helper.active:
            self._settle()  # one SDO transfer at a time: the helper's reads first
        if self._net is None:
            self.open()
        return self._nodes[Axis(axis)]

    def _settle(self) -> None:
        """Wait for the monitoring reads on the helper thread, if any (what went wrong
        stays with them, for their ``readings()``)."""
        with self._jobs_lock:
            jobs = [job for job, _ in self._in_flight]
        if jobs:
            wait_futures(jobs)
            for job in jobs:
                self._forget(job)

    def _sdo(self, axis: Axis, index: int, subindex: int, value: int | None) -> int:
        node = self._node(axis)
        what = (f"node {node.id} read 0x{index:04X}:{subindex:02X}" if value is None else
                f"node {node.id} write 0x{index:04X}:{subindex:02X}={value}")
        with self._sdo_errors(node, what):
            var = node.sdo[index]
            if subindex or not isinstance(var, SdoVariable):  # a record's or array's entry
                var = var[subindex]
            at_s = self._on_helper.at_s if self._on_helper.active else None
            if value is None:
                result = int(var.raw)
                self._log(what, str(result), at_s)
                return result
            var.raw = int(value)
            self._log(what, "OK", at_s)
            return int(value)

    @contextmanager
    def _sdo_errors(self, node: BaseNode402, what: str) -> Iterator[None]:
        """Log an SDO exchange that failed and raise it as the driver's one-line error."""
        try:
            yield
        except SdoCommunicationError:
            self._log(what, "TIMEOUT")
            raise DeviceTimeout(f"cia402 drive node {node.id} on '{self.url}' did not answer "
                                f"'{what}' within {self.timeout_s:g} s") from None
        except SdoAbortedError as exc:
            self._log(what, f"ABORT 0x{exc.code:08X}")
            raise _abort_error(f"cia402 drive node {node.id} on '{self.url}' refused '{what}': "
                               f"SDO abort 0x{exc.code:08X}", exc.code) from None
        except can.CanError as exc:
            self._log(what, "BUS ERROR")
            raise DeviceError(f"CAN bus '{self.url}' failed during '{what}': {exc}") from None

    def _read(self, axis: Axis, index: int, subindex: int = 0) -> int:
        return self._sdo(axis, index, subindex, None)

    def _write(self, axis: Axis, index: int, value: int, subindex: int = 0) -> None:
        self._sdo(axis, index, subindex, value)

    def _set_mode(self, axis: Axis, mode: int) -> None:
        if self._mode.get(axis) == mode:
            return
        self._write(axis, odx.MODES_OF_OPERATION, mode)
        shown = self._read(axis, odx.MODES_DISPLAY)
        if shown != mode:
            raise TableError(f"cia402 drive node {self._node(axis).id} on '{self.url}' shows "
                             f"mode {shown} after mode {mode} was set")
        self._mode[axis] = mode

    # -- state machine ----------------------------------------------------------------
    def drive_state(self, axis: Axis) -> str:
        """The CiA 402 state name (BaseNode402's), e.g. ``OPERATION ENABLED``."""
        node = self._node(axis)
        self._read(axis, odx.STATUSWORD)
        try:
            return node.state
        except SdoCommunicationError:
            raise DeviceTimeout(f"cia402 drive node {node.id} on '{self.url}' did not answer "
                                f"a statusword read within {self.timeout_s:g} s") from None

    def _go_state(self, axis: Axis, target: str) -> None:
        node = self._node(axis)
        what = f"node {node.id} state -> {target}"
        try:
            with self._sdo_errors(node, what):
                node.state = target
        except (RuntimeError, ValueError) as exc:
            self._log(what, f"FAILED {exc}")
            raise TableError(f"cia402 drive node {node.id} on '{self.url}' did not reach "
                             f"{target}: {exc}") from None
        self._log(what, "OK")

    def enable(self, axis: Axis) -> None:
        axis = Axis(axis)
        if self.drive_state(axis) == "FAULT":
            code = self._read(axis, odx.ERROR_CODE)
            raise TableError(f"cia402 drive node {self._node(axis).id} on '{self.url}' has a "
                             f"latched fault (error code 0x{code:04X}); reset it first", code=5)
        self._mode.pop(axis, None)
        self._set_mode(axis, odx.MODE_PROFILE_POSITION)
        self._go_state(axis, "OPERATION ENABLED")

    def reset_fault(self, axis: Axis) -> None:
        """Fault reset (controlword bit 7 rising edge), then back to OPERATION ENABLED."""
        axis = Axis(axis)
        node = self._node(axis)
        if self.drive_state(axis) != "FAULT":
            return
        self._write(axis, odx.CONTROLWORD, 0x0000)
        self._write(axis, odx.CONTROLWORD, odx.CW_FAULT_RESET)
        if self.drive_state(axis) == "FAULT":
            raise TableError(f"cia402 drive node {node.id} on '{self.url}' stays in FAULT "
                             "after a fault reset", code=5)
        self._mode.pop(axis, None)
        self._set_mode(axis, odx.MODE_PROFILE_POSITION)
        self._go_state(axis, "OPERATION ENABLED")

    # -- Turntable --------------------------------------------------------------------
    def limits(self, axis: Axis) -> AxisLimits:
        axis = Axis(axis)
        rate = odx.counts_to_deg(self._read(axis, odx.PROFILE_VELOCITY))
        acc = odx.counts_to_deg(self._read(axis, odx.PROFILE_ACCELERATION))
        lo = self._read(axis, odx.SOFTWARE_POSITION_LIMIT, 1)
        hi = self._read(axis, odx.SOFTWARE_POSITION_LIMIT, 2)
        travel = None
        if lo > -(2**31) or hi < 2**31 - 1:
            travel = (odx.counts_to_deg(lo), odx.counts_to_deg(hi))
        return AxisLimits(max_rate_deg_s=rate, max_accel_deg_s2=acc, travel_deg=travel)

    def set_limits(self, axis: Axis, max_rate_deg_s: float, max_accel_deg_s2: float) -> None:
        axis = Axis(axis)
        for name, value in (("max_rate_deg_s", max_rate_deg_s),
                            ("max_accel_deg_s2", max_accel_deg_s2)):
            if not value > 0:
                raise UsageError(f"table {name} must be positive, got {value}")
        self._write(axis, odx.PROFILE_VELOCITY, odx.deg_to_counts(max_rate_deg_s))
        self._write(axis, odx.PROFILE_ACCELERATION, odx.deg_to_counts(max_accel_deg_s2))
        self._write(axis, odx.PROFILE_DECELERATION, odx.deg_to_counts(max_accel_deg_s2))

    def _start_move(self, axis: Axis, counts: int, relative: bool) -> None:
        self._set_mode(axis, odx.MODE_PROFILE_POSITION)
        self._write(axis, odx.TARGET_POSITION, counts)
        cw = CW_ENABLED | odx.CW_NEW_SETPOINT | odx.CW_CHANGE_IMMEDIATELY
        if relative:
            cw |= odx.CW_RELATIVE
        self._write(axis, odx.CONTROLWORD, cw)
        self._write(axis, odx.CONTROLWORD, CW_ENABLED)  # new set-point bit back to 0

    def move_to(self, axis: Axis, position_deg: float) -> None:
        self._start_move(Axis(axis), odx.deg_to_counts(position_deg), relative=False)

    def move_by(self, axis: Axis, delta_deg: float) -> None:
        self._start_move(Axis(axis), odx.deg_to_counts(delta_deg), relative=True)

    def set_rate(self, axis: Axis, rate_deg_s: float) -> None:
        axis = Axis(axis)
        self._set_mode(axis, odx.MODE_PROFILE_VELOCITY)
        self._write(axis, odx.TARGET_VELOCITY, odx.deg_to_counts(rate_deg_s))
        self._write(axis, odx.CONTROLWORD, CW_ENABLED)  # halt bit back to 0

    def stop(self, axis: Axis) -> None:
        self._write(Axis(axis), odx.CONTROLWORD, CW_ENABLED | odx.CW_HALT)

    def estop(self) -> None:
        """Quick stop on both drives (immediate stop, power off); tries every drive."""
        errors: list[DeviceError] = []
        for axis in (Axis.INNER, Axis.OUTER):
            try:
                self._write(axis, odx.CONTROLWORD, 0x0002)  # quick stop command
            except DeviceError as exc:
                errors.append(exc)
        self._mode.clear()
        if errors:
            raise errors[0]

    def position_rate(self, axis: Axis) -> tuple[float, float]:
        """Two SDO reads (position and velocity actual) instead of status's four or
        five (monitoring needs no state)."""
        axis = Axis(axis)
        return (odx.counts_to_deg(self._read(axis, odx.POSITION_ACTUAL)),
                odx.counts_to_deg(self._read(axis, odx.VELOCITY_ACTUAL)))

    def request_position_rate(self, axes: Sequence[Axis], at_s: float | None = None
                              ) -> Callable[[], list[tuple[float, float]]]:
        """The SDO reads go out now, on a helper thread, while the host works; any other
        exchange waits for them first. Their values (or error) when asked. To drives that
        take pins, up to ``readings_in_flight`` wait their turn on the helper, each
        pinned at the present it was asked at (the drives keep their motion from the
        oldest), their log entries at ``at_s``."""
        while len(self._in_flight) >= self.readings_in_flight:
            oldest, _ = self._in_flight[0]
            wait_futures([oldest])
            self._forget(oldest)
        if self._helper is None:
            self._helper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cia402")
        axes = [Axis(a) for a in axes]
        slot = self.sim_link.horizon_slot() if self._pins and self.sim_link else None

        def reads() -> list[tuple[float, float]]:
            helper = self._on_helper
            helper.active, helper.slot = True, slot
            helper.at_s = at_s if slot is not None else None
            try:
                return [self.position_rate(axis) for axis in axes]
            finally:
                helper.active, helper.slot, helper.at_s = False, None, None

        with self._jobs_lock:
            if slot is not None and not self._in_flight:
                assert self.sim_link is not None
                self.sim_link.keep_history_from(slot)
            job = self._helper.submit(reads)
            self._in_flight.append((job, slot))
        job.add_done_callback(self._forget)

        def readings() -> list[tuple[float, float]]:
            wait_futures([job])
            self._forget(job)
            return job.result()
        return readings

    def _forget(self, job: Future) -> None:
        """A monitoring read is done: the drives keep their motion from the next one's
        present (or from the horizon again)."""
        with self._jobs_lock:
            self._in_flight = [(j, s) for j, s in self._in_flight if j is not job]
            if self._pins and self.sim_link is not None:
                slots = [s for _, s in self._in_flight if s is not None]
                self.sim_link.keep_history_from(slots[0] if slots else None)

    def status(self, axis: Axis) -> AxisStatus:
        axis = Axis(axis)
        sw = self._read(axis, odx.STATUSWORD)
        position = odx.counts_to_deg(self._read(axis, odx.POSITION_ACTUAL))
        rate = odx.counts_to_deg(self._read(axis, odx.VELOCITY_ACTUAL))
        mode_code = self._read(axis, odx.MODES_DISPLAY)
        fault_code = self._read(axis, odx.ERROR_CODE) if sw & odx.SW_FAULT else 0
        state, interlock, mode = odx.states(sw, mode_code)
        return AxisStatus(position_deg=position, rate_deg_s=rate, state=state,
                          fault_code=fault_code, interlock=interlock, mode=mode)
