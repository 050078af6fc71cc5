"""``SerialImu``: a kvh1750 or stim300 IMU on any pyserial URL (/dev/tty*, /dev/pts/N,
socket://host:port, loop://).

Reads take whatever is queued: straight from the descriptor of a posix port, a pty or a
socket:// port (drivers/fdio.py), else ``read(in_waiting or 1)`` with a short port
timeout. Every chunk
goes to ``raw_sink.write_bytes`` before it is decoded, and decoding is the codec's vectorised
``Decoder``. For kvh1750 ``configure`` speaks the ASCII configuration commands; an IMU
that answers nothing is accepted and the rate is taken from configuration.
"""

from __future__ import annotations

import time

import serial

from drivers.errors import DeviceNotFound, ImuSilent, ProtocolError, UsageError
from drivers.fdio import close_port, drain, port_fd, read_waiting
from drivers.imu import kvh1750, stim300
from drivers.imu.base import DecodingImu, ImuBatch
from drivers.imu.framing import FramedDecoder
from drivers.imu.rates import rate_problem
from drivers.port_url import check_port_url
from drivers.replies import SIM_BACKSTOP_S, ReplyWait, SimLink

SERIAL_PROTOCOLS = ("kvh1750", "stim300")
DEFAULT_BAUDRATE = 921600
DEFAULT_RATE_HZ = 200.0
# bytes with no valid frame before the stream is declared garbage (wrong baud/protocol)
GARBAGE_LIMIT_BYTES = 4096
PORT_TIMEOUT_S = 0.02   # one blocking read; read() loops on it up to its own timeout
READ_MAX_BYTES = 65536  # what one read takes at most of a backlog


def make_decoder(protocol: str, rate_hz: float) -> FramedDecoder:
    """The stream decoder for a serial protocol name."""
    if protocol == "kvh1750":
        return kvh1750.Decoder(rate_hz)
    if protocol == "stim300":
        return stim300.Decoder(rate_hz)
    raise UsageError(f"IMU protocol '{protocol}': expected one of {', '.join(SERIAL_PROTOCOLS)}")


class SerialImu(DecodingImu):
    """A serial IMU; see the module docstring."""

    _decoder: FramedDecoder

    def __init__(self, port_url: str, protocol: str = "kvh1750",
                 baudrate: int = DEFAULT_BAUDRATE, rate_hz: float | None = None,
                 raw_sink=None, command_timeout_s: float = 0.5,
                 coalesce_s: float = 0.01, sim_link: SimLink | None = None) -> None:
        make_decoder(protocol, DEFAULT_RATE_HZ)   # validates the name
        if not port_url:
            raise UsageError("IMU port: expected a serial port or pyserial URL, got nothing")
        self.protocol = protocol
        self.port_url = port_url
        self.baudrate = int(baudrate)
        self._rate_cfg = rate_hz
        self._rate = float(rate_hz or DEFAULT_RATE_HZ)
        self.raw_sink = raw_sink
        self.command_timeout_s = command_timeout_s
        self.sim_link = sim_link  # simulation: replies wait on the device (drivers/replies.py)
        self.coalesce_s = coalesce_s
        self._last_return = 0.0
        self._eof = False
        self.answers_commands: bool | None = None
        self._ser: serial.SerialBase | None = None
        self._fd: int | None = None  # a posix port's descriptor, read directly (fdio.py)
        self._decoder = make_decoder(protocol, self._rate)
        self._configured = False
        self._pending: list[ImuBatch] = []   # decoded during configure, not yet read

    def open(self) -> None:
        if self._ser is not None:
            return
        check_port_url(self.port_url, "IMU port")
        try:
            write_s = 1.0 if self.sim_link is None else SIM_BACKSTOP_S
            self._ser = serial.serial_for_url(self.port_url, baudrate=self.baudrate,
                                              timeout=PORT_TIMEOUT_S, write_timeout=write_s)
        except (serial.SerialException, OSError, ValueError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise DeviceNotFound(f"IMU port '{self.port_url}': cannot open ({reason}); "
                                 "expected a serial device or a pyserial URL") from None
        self._fd = port_fd(self._ser)

    def close(self) -> None:
        ser, self._ser, self._fd = self._ser, None, None
        if ser is not None:
            try:
                close_port(ser)
            except (serial.SerialException, OSError):
                pass

    # -- low-level I/O ----------------------------------------------------------------
    def _port(self) -> serial.SerialBase:
        if self._ser is None:
            self.open()
        return self._ser

    def _read_chunk(self, wait_s: float) -> bytes:
        """Whatever has arrived, waiting at most ``wait_s`` for the first byte."""
        ser = self._port()
        try:
            if self._fd is not None:  # a posix port or a socket: from its descriptor
                return read_waiting(self._fd, PORT_TIMEOUT_S if wait_s > 0 else 0.0,
                                    READ_MAX_BYTES)
            waiting = ser.in_waiting
            if waiting:
                return self._backlog(ser, ser.read(waiting))
            # the port timeout stays fixed: pyserial reconfigures the port on every change
            data = ser.read(1) if wait_s > 0 else b""
            return self._backlog(ser, data) if data else data
        except (serial.SerialException, OSError) as exc:
            if self._ser is None:
                raise EOFError("IMU port closed") from None
            raise EOFError(f"IMU port '{self.port_url}' closed: {exc}") from None

    def _more(self) -> bytes:
        """What is queued now, after a chunk was read; b"" if nothing or the port failed
        (the next read says so)."""
        try:
            if self._fd is not None:
                return drain(self._fd, READ_MAX_BYTES)
            more = self._ser.in_waiting if self._ser is not None else 0
            return self._ser.read(more) if more and self._ser is not None else b""
        except (serial.SerialException, OSError):
            return b""

    @staticmethod
    def _backlog(ser: serial.SerialBase, data: bytes) -> bytes:
        """``data`` and what is queued behind it (a pty hands over ~4 KB a read while
        more waits): one chunk, one decode, one runner pass. A port that closes behind
        them keeps these bytes; the next read ends the stream."""
        while len(data) < READ_MAX_BYTES:
            try:
                more = ser.in_waiting
                if not more:
                    break
                data += ser.read(more)
            except (serial.SerialException, OSError):
                break
        return data

    def _write(self, text: str) -> None:
        try:
            self._port().write(text.encode("ascii"))
        except (serial.SerialException, OSError) as exc:
            raise DeviceNotFound(f"IMU port '{self.port_url}': write failed ({exc})") from None

    def _command(self, text: str, answer: bytes) -> tuple[str | None, bytes, bytes]:
        """Send one configuration line; return (reply line or None, bytes before it, after)."""
        wait = ReplyWait(self.command_timeout_s, self.sim_link, "imu")
        self._write(text + "\n")
        buf = b""
        while not wait.expired() and not self._eof:
            try:
                buf += self._read_chunk(wait.slice_s())
            except EOFError:
                self._eof = True          # the stream ended while we waited: keep its bytes
                break
            at = buf.rfind(answer)
            if at >= 0:
                end = buf.find(b"\n", at)
                if end >= 0:
                    return buf[at:end].decode("ascii", "replace").strip(), buf[:at], buf[end + 1:]
        return None, buf, b""

    # -- Imu ----------------------------------------------------------------------------
    def configure(self, rate_hz: float | None = None) -> float:
        """kvh1750: set (``=DR``) or query (``?DR``) the rate in config mode; otherwise,
        or if the IMU answers nothing, use ``rate_hz`` or the configured rate."""
        wanted = rate_hz if rate_hz is not None else self._rate_cfg
        problem = None if wanted is None else rate_problem(self.protocol, wanted)
        if problem:
            raise UsageError(f"IMU rate {wanted} Hz: {problem}")
        leftover = b""
        rate = float(wanted or DEFAULT_RATE_HZ)
        if self.protocol == "kvh1750":
            reply, before, after = self._command("=CONFIG,1", b"CONFIG,1")
            self.answers_commands = reply is not None
            if reply is None:
                leftover = before                    # a streaming IMU that ignores us
            else:
                rate = self._configure_kvh(wanted)
                reply, _, leftover = self._command("=CONFIG,0", b"CONFIG,0")
                if reply is None:
                    raise ProtocolError(f"IMU port '{self.port_url}': no answer to "
                                        "'=CONFIG,0'; expected 'CONFIG,0'")
        self._rate = rate
        self._decoder = make_decoder(self.protocol, rate)
        self._configured = True
        if leftover:
            self._pending.append(self._feed(leftover))
        return rate

    def _configure_kvh(self, wanted: float | None) -> float:
        text = f"=DR,{int(wanted)}" if wanted is not None else "?DR"
        reply, _, _ = self._command(text, b"DR,")
        try:
            rate = float(reply.split(",")[1]) if reply else None
        except (IndexError, ValueError):
            rate = None
        if rate is None:
            raise ProtocolError(f"IMU port '{self.port_url}': answer {reply!r} to '{text}'; "
                                "expected 'DR,<hz>'")
        if wanted is not None and rate != float(wanted):
            raise ProtocolError(f"IMU port '{self.port_url}': asked for {int(wanted)} Hz, "
                                f"the IMU answered 'DR,{rate:g}'")
        reply, _, _ = self._command("?ROTFMT", b"ROTFMT,")
        if reply != "ROTFMT,DELTA":
            raise ProtocolError(f"IMU port '{self.port_url}': answer {reply!r} to '?ROTFMT'; "
                                "expected 'ROTFMT,DELTA' (delta-angle output)")
        return rate

    def _feed(self, data: bytes) -> ImuBatch:
        if self.raw_sink is not None:
            self.raw_sink.write_bytes(data)
        batch = self._decoder.feed(data)
        if self._decoder.bytes_since_frame > GARBAGE_LIMIT_BYTES:
            what = "without one valid" if not self.health.frames else "since the last valid"
            raise ProtocolError(
                f"IMU port '{self.port_url}': {self._decoder.bytes_since_frame} bytes at "
                f"{self.baudrate} baud {what} {self.protocol} frame; expected {self.protocol} "
                "frames (wrong baud rate, protocol or device?)")
        return batch

    def read(self, timeout_s: float = 0.5) -> ImuBatch:
        if not self._configured:
            self.configure()
        if self._pending:
            batch = ImuBatch.concat(self._pending)
            self._pending = []
            return batch
        if self._eof:
            raise EOFError(f"IMU port '{self.port_url}' closed")
        deadline = time.monotonic() + timeout_s
        while True:
            data = self._read_chunk(max(deadline - time.monotonic(), 0.0))
            if data:
                # coalesce: a 1000 Hz IMU sends a frame a millisecond; decoding every few
                # milliseconds instead keeps the reader's CPU low at no cost in IMU time
                wait = self._last_return + self.coalesce_s - time.monotonic()
                # only a trickle is worth waiting for: a chunk that already holds the
                # coalescing window's worth of frames (a fast simulation, a backlog) is
                # decoded at once
                trickle = len(data) < self.coalesce_s * self._rate * self._decoder.frame_len
                # (not in a lockstep simulation: there the device waits on the host, and
                # waiting on the wall clock only holds both up)
                if wait > 0 and trickle and self.sim_link is None:
                    time.sleep(wait)
                    data += self._more()
                self._last_return = time.monotonic()
                return self._feed(data)
            if time.monotonic() >= deadline:
                raise ImuSilent(f"IMU port '{self.port_url}': no byte for {timeout_s:g} s; "
                                f"expected {self.protocol} frames at {self._rate:g} Hz")
