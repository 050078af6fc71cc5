"""``scpi-table`` driver: a two-axis rate table speaking the ACUTROL-style ASCII command
language of wire-protocols.md, over any pyserial ``serial_for_url`` port (a serial
device or pty path, or ``socket://host:port`` for TCP).

Every command gets exactly one reply line. A reply ``ERR <code> <text>`` becomes a
TableError (``LimitExceeded`` for 4, ``InterlockOpen`` for 3); a table that does not
reply within ``timeout_s`` raises DeviceTimeout. Timeouts live in the I/O, so nothing
here can hang.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Sequence

import serial

from drivers.errors import DeviceError, ProtocolError, UsageError, refusal
from drivers.replies import SIM_BACKSTOP_S, ReplyWait, SimLink
from drivers.table.base import Axis, AxisLimits, AxisStatus, CommandLog, Turntable
from drivers.table.scpi_lines import InFlight, parse_error_reply, parse_state, scpi_number
from drivers.table.scpi_port import LinePort
from drivers.table.scpi_watchdog import Keepalive, check_watchdog_s, locked

PINNED_BATCH = 4  # pinned readings written to the table in one write


class ScpiTable(Turntable):
    """Driver for a ``scpi-table`` controller on ``port_url``."""

    protocol = "scpi-table"

    def __init__(self, port_url: str, timeout_s: float = 1.0,
                 command_log: CommandLog | None = None, baudrate: int = 115200,
                 sim_link: SimLink | None = None, watchdog_s: float = 0.0) -> None:
        if not timeout_s > 0:
            raise UsageError(f"table timeout_s must be positive, got {timeout_s}")
        self.port_url = port_url
        self.timeout_s = float(timeout_s)
        self.sim_link = sim_link  # simulation: replies wait on the device (drivers/replies.py)
        self.command_log = command_log
        self.baudrate = baudrate
        # a write that blocks this long is a timeout (simulation: the device's word)
        self._port = LinePort(port_url, baudrate, self.timeout_s,
                              self.timeout_s if sim_link is None else SIM_BACKSTOP_S)
        self._mode: dict[Axis, str] = {}
        self._in_flight: deque[InFlight] = deque()  # requests whose replies are unread
        self._pins = False  # the simulated table acts on each line when it was sent
        self.watchdog_s = check_watchdog_s(watchdog_s)  # the table stops on host loss
        self._io_lock = threading.RLock()  # one exchange on the wire at a time
        self._keepalive: Keepalive | None = None

    # -- connection -------------------------------------------------------------------
    def open(self) -> None:
        if self._port.is_open:
            return
        self._port.open()
        # a simulated table that acts on each line at the host's present when it was sent
        # answers a reading the same however late it is read: several may be on their way
        self._pins = self.sim_link is not None and self.sim_link.pins_commands("table")
        self._allow_readings(self._pins)
        if self.watchdog_s:
            self._keepalive = Keepalive(self.command, self.query, self._io_lock,
                                        self.watchdog_s, self.port_url).arm()

    def fall_silent(self) -> None:
        if self._keepalive is None:
            raise UsageError("the host watchdog is not armed (table watchdog_s = 0)")
        self._keepalive.stop(self.timeout_s + 1.0)

    def close(self) -> None:
        """Disarm the host watchdog, then close the port."""
        keepalive, self._keepalive = self._keepalive, None
        if keepalive is not None:
            keepalive.disarm(self.timeout_s + 1.0)
        with self._io_lock:
            if self._port.is_open:
                try:
                    self._port.close()
                finally:
                    self._drop()

    # -- one exchange -----------------------------------------------------------------
    def query(self, command: str) -> str:
        """Send one command line and return its reply; ``ERR`` replies raise."""
        return self.exchange([command])[0]

    def exchange(self, commands: Sequence[str]) -> list[str]:
        """Send command lines in one write and return their replies in order (each
        command gets exactly one reply line, so they pipeline); every reply is read and
        logged before the first ``ERR`` raises."""
        return self._receive(self._send(commands))

    @locked
    def _send(self, commands: Sequence[str], at_s: float | None = None,
              queued: bool = False) -> InFlight:
        """Write the command lines; their replies are read by ``_receive``. The requests
        in flight have their replies read first, so no reply is taken for another's;
        ``queued`` (a reading): only while ``readings_in_flight`` are on their way. To a
        table that pins lines, the pinned readings waiting to go out go in the same
        write as a command, and their replies are read with its own."""
        if not self._port.is_open:
            self.open()
        while self._in_flight and (len(self._in_flight) >= self.readings_in_flight
                                   or not (queued or self._pins)):
            self._settle(self._in_flight[0])
        sent = InFlight(tuple(commands), ReplyWait(self.timeout_s, self.sim_link, "table"),
                         at_s)
        data = "".join(c + "\n" for c in commands).encode("ascii")
        try:
            if not self._in_flight:  # a late reply to a timed-out command is not this one's
                self._port.discard_input()
            if self._pins and queued:  # pinned: it may go out with the next ones
                sent.unwritten = data
                self._pin(len(commands))
                self._in_flight.append(sent)
                if sum(s.unwritten is not None for s in self._in_flight) >= PINNED_BATCH:
                    self._flush()
                return sent
            self._in_flight.append(sent)
            sent.unwritten = data
            self._pin(len(commands))
            self._flush()
        except (serial.SerialException, OSError) as exc:
            for c in commands:
                self._log(c, "DISCONNECTED", at_s)
            raise self._unwritable(commands[0], exc) from None
        return sent

    def _pin(self, lines: int) -> None:
        if self._pins:
            assert self.sim_link is not None  # pins only on a simulated link
            self.sim_link.pin_commands("table", lines)

    def _drop(self) -> None:
        """Forget the requests in flight (their replies may be out of step: the next
        exchange discards what has come), unpinning the lines never written."""
        lines = sum(len(s.commands) for s in self._in_flight if s.unwritten is not None)
        if lines and self._pins:
            assert self.sim_link is not None
            self.sim_link.unpin_commands("table", lines)
        self._in_flight.clear()

    def _unwritable(self, command: str, exc: BaseException) -> DeviceError:
        return DeviceError(f"table on '{self.port_url}' cannot be written ('{command}'): "
                           f"{exc}")

    def _flush(self) -> None:
        """Write the requests that wait to go out (pinned readings), in one write: one
        wake-up of the table for several readings. A failed or interrupted write drops
        every request in flight."""
        waiting = [s for s in self._in_flight if s.unwritten is not None]
        if not waiting:
            return
        data = b"".join(s.unwritten for s in waiting if s.unwritten is not None)
        try:
            self._write(data)
        except (serial.SerialException, OSError) as exc:
            for s in waiting:
                for c in s.commands:
                    self._log(c, "DISCONNECTED", s.at_s)
            error = self._unwritable(waiting[0].commands[0], exc)
            for s in self._in_flight:
                s.error, s.replies = error, []
            self._drop()
            raise error from None
        except BaseException:
            self._drop()
            raise
        for s in waiting:
            s.unwritten = None

    def _settle(self, upto: InFlight | None = None) -> None:
        """Read and log the replies of the requests in flight, in the order sent, up to
        ``upto`` (None: all), keeping what went wrong for their ``_receive``; the ones
        waiting to go out are written first, so the table answers them meanwhile. A
        request that fails fails every one sent after it too: the replies may be out of
        step."""
        while self._in_flight:
            sent = self._in_flight[0]
            if any(s.unwritten is not None for s in self._in_flight):
                try:
                    self._flush()
                except DeviceError:  # kept by each request dropped
                    return
            self._in_flight.popleft()
            replies: list[str] = []
            try:
                for c in sent.commands:
                    reply = self._port.read_line(c, sent.wait, self._log)
                    self._log(c, reply, sent.at_s)
                    replies.append(reply)
            except DeviceError as exc:
                for later in self._in_flight:
                    later.error, later.replies = exc, []
                self._drop()
                sent.error = exc
            except BaseException:  # interrupted (a signal): the replies are out of step
                self._drop()
                raise
            sent.replies = replies
            if sent is upto:
                return

    @locked
    def _receive(self, sent: InFlight) -> list[str]:
        """The replies of ``sent`` (read now if still in flight); ``ERR`` raises."""
        if sent.replies is None and sent in self._in_flight:
            self._settle(sent)
        if sent.error is not None:
            raise sent.error
        if sent.replies is None:  # its read was interrupted (a signal), or the port closed
            raise DeviceError(f"table on '{self.port_url}': the replies to "
                              f"'{sent.commands[0]}' were not read")
        for c, reply in zip(sent.commands, sent.replies):
            err = parse_error_reply(reply)
            if err is not None:
                code, _text = err
                msg = f"table on '{self.port_url}' refused '{c}': {reply}"
                raise refusal(msg, code)
        return sent.replies

    def _write(self, data: bytes) -> None:
        if self._keepalive is not None:
            self._keepalive.touch()
        self._port.write(data)

    def command(self, command: str) -> None:
        """A command whose reply must be ``OK``."""
        reply = self.query(command)
        if reply != "OK":
            raise ProtocolError(f"table on '{self.port_url}' answered '{command}' with "
                                f"'{reply}' (expected OK)")

    def _float(self, command: str, reply: str) -> float:
        """``command``'s reply as a number."""
        try:
            return float(reply)
        except ValueError:
            raise ProtocolError(f"table on '{self.port_url}' answered '{command}' with "
                                f"'{reply}' (expected a number)") from None

    # -- Turntable --------------------------------------------------------------------
    def idn(self) -> str:
        return self.query("*IDN?")

    def enable(self, axis: Axis) -> None:
        a = int(Axis(axis))
        self.command(f":interlock:close {a}")
        self.command(f":mode:position {a}")
        self._mode[Axis(a)] = "Position"

    def _ensure_mode(self, axis: Axis, mode: str) -> None:
        if self._mode.get(axis) != mode:
            self.command(f":mode:{mode.lower()} {int(axis)}")
            self._mode[axis] = mode

    def limits(self, axis: Axis) -> AxisLimits:
        command = f":limit? {int(Axis(axis))}"
        reply = self.query(command)
        try:
            rate, acc = (float(v) for v in reply.split(","))
        except ValueError:
            raise ProtocolError(f"table on '{self.port_url}' answered '{command}' with "
                                f"'{reply}' (expected <rate>,<acc>)") from None
        return AxisLimits(max_rate_deg_s=rate, max_accel_deg_s2=acc)

    def set_limits(self, axis: Axis, max_rate_deg_s: float, max_accel_deg_s2: float) -> None:
        a = int(Axis(axis))
        self.command(f":limit:rate {a},{scpi_number(max_rate_deg_s)}")
        self.command(f":limit:acc {a},{scpi_number(max_accel_deg_s2)}")

    def move_to(self, axis: Axis, position_deg: float) -> None:
        axis = Axis(axis)
        self._ensure_mode(axis, "Position")
        self.command(f":demand:position {int(axis)},{scpi_number(position_deg)}")

    def move_by(self, axis: Axis, delta_deg: float) -> None:
        axis = Axis(axis)
        self._ensure_mode(axis, "Position")
        self.command(f":demand:delta {int(axis)},{scpi_number(delta_deg)}")

    def set_rate(self, axis: Axis, rate_deg_s: float) -> None:
        axis = Axis(axis)
        self._ensure_mode(axis, "Rate")
        self.command(f":demand:rate {int(axis)},{scpi_number(rate_deg_s)}")

    def stop(self, axis: Axis) -> None:
        self.command(f":stop {int(Axis(axis))}")

    def estop(self) -> None:
        self.command(":estop")
        self._mode.clear()

    def reset_fault(self, axis: Axis) -> None:
        """Unlatch a drive fault (``:fault:reset``, our extension); then ``enable``."""
        self.command(f":fault:reset {int(Axis(axis))}")
        self._mode.pop(Axis(axis), None)

    def position_rate(self, axis: Axis) -> tuple[float, float]:
        """Two queries in one exchange instead of status's five (monitoring needs no
        state)."""
        return self.request_position_rate([axis])()[0]

    def request_position_rate(self, axes: Sequence[Axis], at_s: float | None = None
                              ) -> Callable[[], list[tuple[float, float]]]:
        """The queries go out now, in one write; their replies are read when asked
        (or before the next exchange that is not a reading), so the host works while
        the table answers."""
        commands = [c for axis in axes for c in (f":read:position? {int(Axis(axis))}",
                                                 f":read:rate? {int(Axis(axis))}")]
        sent = self._send(commands, at_s, queued=True)

        def readings() -> list[tuple[float, float]]:
            replies = self._receive(sent)
            values = [self._float(c, r) for c, r in zip(commands, replies)]
            return list(zip(values[0::2], values[1::2]))
        return readings

    def status(self, axis: Axis) -> AxisStatus:
        a = int(Axis(axis))
        commands = (f":read:position? {a}", f":read:rate? {a}", f":read:status? {a}",
                    f":interlock? {a}", f":mode? {a}")
        position_text, rate_text, state, interlock, mode = self.exchange(commands)
        position = self._float(commands[0], position_text)
        rate = self._float(commands[1], rate_text)
        try:
            state, fault_code = parse_state(state)
        except ValueError:
            raise ProtocolError(f"table on '{self.port_url}' answered ':read:status? {a}' "
                                f"with '{state}' (expected InPosition, Moving, Stopped "
                                "or Fault:<code>)") from None
        self._mode[Axis(a)] = mode
        return AxisStatus(position_deg=position, rate_deg_s=rate, state=state,
                          fault_code=fault_code, interlock=interlock, mode=mode)
