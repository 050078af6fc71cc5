"""Simulated CiA 402 turntable drives: each axis is a ``canopen.LocalNode`` (node 1 inner,
node 2 outer) on a python-can bus, with the CiA 402 state machine and profile position
(and profile velocity) mode acting on the axes of the one simulated World.

Refusals are SDO aborts (docs/table-protocols.md): beyond a limit 0x06090030, not
ready 0x08000022, fault latched 0x08000020. Fault knobs: TableFaults (no reply, refuse
an object, timed fault, interlock trip).

A drive given a consumer heartbeat time (0x1016:01) watches that producer's heartbeat
from the first one it hears; when none comes for that time (wall clock, as on a real
bus), it carries out its abort connection option (0x6007) once.
"""

from __future__ import annotations

import threading
import time

import canopen
from canopen.sdo import SdoAbortedError

from drivers.can_bus import NOTIFIER_POLL_S, open_bus, parse_can_url
from drivers.can_link import LinkClosed
from drivers.errors import InterlockOpen, LimitExceeded, TableError
from drivers.sim.table_common import TableFaults
from drivers.sim.table_world import WorldTable
from drivers.table import cia402_od as odx
from drivers.table.base import HOST_LOST_FAULT

SOD, READY, SWITCHED_ON, ENABLED, QUICK_STOP, FAULT = (
    "SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED",
    "QUICK STOP ACTIVE", "FAULT")
_STATE_BITS = {SOD: 0x40, READY: 0x21, SWITCHED_ON: 0x23, ENABLED: 0x27, QUICK_STOP: 0x07,
               FAULT: 0x08}
_MODE_NAMES = {odx.MODE_PROFILE_POSITION: "Position", odx.MODE_PROFILE_VELOCITY: "Rate"}
_REFUSE_ABORT = {3: odx.ABORT_DEVICE_STATE, 4: odx.ABORT_VALUE_RANGE,
                 5: odx.ABORT_FAULT_LATCHED}


def _abort_for(exc: Exception) -> SdoAbortedError:
    if isinstance(exc, LimitExceeded):
        return SdoAbortedError(odx.ABORT_VALUE_RANGE)
    if isinstance(exc, InterlockOpen):
        return SdoAbortedError(odx.ABORT_DEVICE_STATE)
    return SdoAbortedError(odx.ABORT_FAULT_LATCHED)


class SimDrive:
    """One axis drive: a LocalNode whose objects read and command a World axis."""

    def __init__(self, table: WorldTable, axis: int, node_id: int, faults: TableFaults,
                 lock: threading.RLock) -> None:
        self.table = table
        self.axis = int(axis)
        self.faults = faults
        self.lock = lock
        rate, acc = table.hw_limits(axis)
        self.node = canopen.LocalNode(node_id, odx.make_object_dictionary(node_id, rate, acc))
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        self.state = SOD
        self.mode_code = odx.MODE_PROFILE_POSITION
        self.control = 0
        self.target_counts = 0
        self.target_velocity = 0
        self.error_code = 0
        self.on_loss = odx.ON_LOSS_FAULT  # 0x6007
        self.network: canopen.Network | None = None
        self.consumer: tuple[int, float] | None = None  # (producer node-ID, timeout s)
        self.heard_s: float | None = None  # monotonic time of its last heartbeat
        table.interlock(axis, False)  # a drive powers up with its power stage off

    def attach(self, network: canopen.Network) -> None:
        self.network = network
        network.add_node(self.node)
        # Route SDO requests through the fault knobs (silence) before the server sees them.
        network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        network.subscribe(self.node.sdo.rx_cobid, self._on_sdo_request)

    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """One SDO request frame, at the slot the host pinned it at, if it did."""
        with self.lock, self.table.line():
            self.table.apply_faults(self.faults)
            if self.faults.count_and_check_silent(self.table.now_s()):
                self.table.note_unanswered()
                return
            try:
                self.node.sdo.on_request(can_id, data, timestamp)
            except LinkClosed:  # the bench closed its end before the answer: none due
                pass

    # -- derived state ----------------------------------------------------------------
    def sync(self) -> None:
        """Follow the world: a latched fault means FAULT; a tripped interlock, no power."""
        st = self.table.status(self.axis)
        if st.fault_code and self.state != FAULT:
            self.state = FAULT
            self.error_code = int(st.fault_code)
        elif self.state == ENABLED and st.interlock != "Closed":
            self.state = SOD

    def statusword(self) -> int:
        self.sync()
        st = self.table.status(self.axis)
        sw = _STATE_BITS[self.state] | 0x0200  # bit 9: remote
        if self.state in (READY, SWITCHED_ON, ENABLED):
            sw |= 0x0010  # voltage enabled
        if st.settled:
            sw |= odx.SW_TARGET_REACHED
        if st.state == "Stopped":
            sw |= odx.SW_STOPPED_NOT_AT_TARGET
        if self.control & odx.CW_NEW_SETPOINT:
            sw |= odx.SW_SETPOINT_ACK
        return sw

    # -- object reads -----------------------------------------------------------------
    def _on_read(self, index: int, subindex: int, od) -> int | None:
        t = self.table
        if index == odx.STATUSWORD:
            return self.statusword()
        if index == odx.POSITION_ACTUAL:
            return odx.deg_to_counts(t.status(self.axis).position_deg)
        if index == odx.VELOCITY_ACTUAL:
            return odx.deg_to_counts(t.status(self.axis).rate_deg_s)
        if index in (odx.MODES_DISPLAY, odx.MODES_OF_OPERATION):
            return self.mode_code
        if index == odx.ERROR_CODE:
            self.sync()
            return self.error_code if self.state == FAULT else 0
        if index == odx.PROFILE_VELOCITY:
            return odx.deg_to_counts(t.limits(self.axis)[0])
        if index in (odx.PROFILE_ACCELERATION, odx.PROFILE_DECELERATION):
            return odx.deg_to_counts(t.limits(self.axis)[1])
        if index == odx.SOFTWARE_POSITION_LIMIT and subindex in (1, 2):
            travel = t.travel(self.axis)
            if travel is None:
                return -(2**31) if subindex == 1 else 2**31 - 1
            return odx.deg_to_counts(travel[subindex - 1])
        if index == odx.TARGET_POSITION:
            return self.target_counts
        if index == odx.TARGET_VELOCITY:
            return self.target_velocity
        if index == odx.CONTROLWORD:
            return self.control
        return None

    # -- object writes ----------------------------------------------------------------
    def _on_write(self, index: int, subindex: int, od, data: bytes) -> None:
        refused = {c.lower() for c in self.faults.refuse_commands}
        if f"0x{index:04x}" in refused:
            raise SdoAbortedError(_REFUSE_ABORT.get(self.faults.refuse_code,
                                                    odx.ABORT_DEVICE_STATE))
        value = od.decode_raw(data)
        if index == odx.CONSUMER_HEARTBEAT:
            self._watch(int(value))
            return
        if index == odx.ABORT_CONNECTION_OPTION:
            if value not in range(4):
                raise SdoAbortedError(odx.ABORT_VALUE_RANGE)
            self.on_loss = int(value)
            return
        try:
            self._write(index, value)
        except TableError as exc:
            raise _abort_for(exc) from None

    def _write(self, index: int, value: int) -> None:
        t = self.table
        self.sync()
        if index == odx.CONTROLWORD:
            self._controlword(int(value))
        elif index == odx.MODES_OF_OPERATION:
            if value not in _MODE_NAMES:
                raise SdoAbortedError(odx.ABORT_VALUE_RANGE)
            if self.state == ENABLED:
                t.set_mode(self.axis, _MODE_NAMES[value])
            self.mode_code = int(value)
        elif index == odx.TARGET_POSITION:
            self.target_counts = int(value)
        elif index == odx.TARGET_VELOCITY:
            if abs(odx.counts_to_deg(value)) > t.limits(self.axis)[0] + 1e-9:
                raise SdoAbortedError(odx.ABORT_VALUE_RANGE)
            self.target_velocity = int(value)
            if (self.state == ENABLED and self.mode_code == odx.MODE_PROFILE_VELOCITY
                    and not self.control & odx.CW_HALT):
                t.set_rate(self.axis, odx.counts_to_deg(value))
        elif index == odx.PROFILE_VELOCITY:
            t.set_limits(self.axis, rate_deg_s=odx.counts_to_deg(value))
        elif index in (odx.PROFILE_ACCELERATION, odx.PROFILE_DECELERATION):
            t.set_limits(self.axis, accel_deg_s2=odx.counts_to_deg(value))

    # -- host heartbeat ---------------------------------------------------------------
    def _watch(self, entry: int) -> None:
        """0x1016:01 written: watch producer ``entry >> 16`` with a timeout of its low 16
        bits in ms (0: stop watching); monitoring starts at its next heartbeat."""
        producer, ms = (entry >> 16) & 0x7F, entry & 0xFFFF
        if self.consumer is not None and self.network is not None:
            self.network.unsubscribe(0x700 + self.consumer[0], self._on_heartbeat)
        self.consumer, self.heard_s = None, None
        if ms and producer and self.network is not None:
            self.consumer = (producer, ms / 1000.0)
            self.network.subscribe(0x700 + producer, self._on_heartbeat)

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self.heard_s = time.monotonic()

    def check_heartbeat(self) -> None:
        """The host lost (no heartbeat for the consumer time): the 0x6007 reaction, once."""
        heard, consumer = self.heard_s, self.consumer
        if consumer is None or heard is None or time.monotonic() - heard <= consumer[1]:
            return
        self._watch(0)
        t, action = self.table, self.on_loss
        if action == odx.ON_LOSS_NOTHING or self.state != ENABLED:
            return
        if action == odx.ON_LOSS_DISABLE_VOLTAGE:
            t.interlock(self.axis, False)  # power stage off: immediate stop
            self.state = SOD
            return
        if action == odx.ON_LOSS_FAULT:  # a ramp to rest, the fault latched meanwhile
            t.inject_fault(self.axis, HOST_LOST_FAULT, ramp=True)
            self.sync()
        else:  # quick stop: a ramp to rest, then hold
            t.stop(self.axis)
            self.state = QUICK_STOP

    def _controlword(self, cw: int) -> None:
        """The CiA 402 state machine, then the profile-mode bits (on their edges)."""
        t = self.table
        prev, self.control = self.control, cw
        if self.state == FAULT:
            if cw & odx.CW_FAULT_RESET and not prev & odx.CW_FAULT_RESET:
                t.reset_fault(self.axis)
                if not t.status(self.axis).fault_code:
                    self.state, self.error_code = SOD, 0
            elif cw & odx.CW_NEW_SETPOINT or cw & 0xF == 0xF:
                self.control = prev
                raise TableError(f"axis {self.axis}: fault {self.error_code} latched", code=5)
            return
        was = self.state
        if not cw & 0x2:                       # disable voltage
            new = SOD
        elif not cw & 0x4:                     # quick stop
            if was == ENABLED:
                t.estop(self.axis)
            new = SOD if was != SOD else SOD
        elif not cw & 0x1:                     # shutdown
            new = READY if was in (SOD, SWITCHED_ON, ENABLED) else was
        elif not cw & 0x8:                     # switch on
            new = SWITCHED_ON if was in (READY, ENABLED) else was
        else:                                  # enable operation
            if was not in (SWITCHED_ON, QUICK_STOP, ENABLED):
                self.control = prev
                raise InterlockOpen(f"axis {self.axis}: {was}, cannot enable operation")
            new = ENABLED
        if was == ENABLED and new != ENABLED:
            t.interlock(self.axis, False)      # power stage off: immediate stop
        if new == ENABLED and was != ENABLED:
            t.interlock(self.axis, True)
            t.set_mode(self.axis, _MODE_NAMES[self.mode_code])
        self.state = new
        if new != ENABLED or was != ENABLED:
            return
        rose = cw & ~prev
        fell = prev & ~cw
        if rose & odx.CW_HALT:
            t.stop(self.axis)
        elif cw & odx.CW_HALT:
            return
        elif fell & odx.CW_HALT and self.mode_code == odx.MODE_PROFILE_VELOCITY:
            t.set_rate(self.axis, odx.counts_to_deg(self.target_velocity))
        if rose & odx.CW_NEW_SETPOINT and self.mode_code == odx.MODE_PROFILE_POSITION:
            deg = odx.counts_to_deg(self.target_counts)
            try:
                if cw & odx.CW_RELATIVE:
                    t.move_by(self.axis, deg)
                else:
                    t.move_to(self.axis, deg)
            except TableError:
                self.control = prev  # refused: no set-point was taken
                raise


class Cia402TableServer:
    """Both axis drives on one python-can bus (``url`` like ``can://virtual/bench``)."""

    def __init__(self, world, url: str = "can://virtual/bench", node_ids=(1, 2),
                 faults: TableFaults | None = None) -> None:
        self.url = url
        self.interface, self.channel = parse_can_url(url)
        self.faults = faults or TableFaults()
        self.table = WorldTable(world)
        self.table.arm(self.faults, takes_pins=True)  # WorldTable.line, each SDO request
        self.lock = threading.RLock()
        self.drives = [SimDrive(self.table, axis, nid, self.faults, self.lock)
                       for axis, nid in zip((1, 2), node_ids)]
        self.network: canopen.Network | None = None

    def start(self) -> Cia402TableServer:

        self.network = canopen.Network(open_bus(self.url))
        self.network.NOTIFIER_CYCLE = NOTIFIER_POLL_S
        self.network.connect()
        for drive in self.drives:
            drive.attach(self.network)
        return self

    def tick(self) -> None:
        """Fire due timed faults without waiting for a request (WorldClock on_tick)."""
        with self.lock:
            self.table.apply_faults(self.faults)
            for drive in self.drives:
                drive.check_heartbeat()
                drive.sync()

    def close(self) -> None:
        if self.network is not None:
            self.network.disconnect()
            self.network = None

    def __enter__(self) -> Cia402TableServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve_cia402(world, *, url: str = "can://virtual/bench", node_ids=(1, 2),
                 faults: TableFaults | None = None) -> Cia402TableServer:
    """Start the two simulated CiA 402 drives on ``url``; returns the started server."""
    return Cia402TableServer(world, url=url, node_ids=node_ids, faults=faults).start()
