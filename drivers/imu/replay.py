"""``ReplayImu``: a recording (``bench.recorder.Recorder``'s ``raw/`` directory) played
back through the same decoder as the live driver. Implements ``Imu``; ``read`` raises
EOFError at the end of the recording."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import IO, TYPE_CHECKING

from drivers.candump_log import CandumpLog
from drivers.errors import DeviceNotFound, UsageError
from drivers.imu.base import DecodingImu, ImuBatch
from drivers.imu.framing import FramedDecoder
from drivers.imu.serial_imu import make_decoder

if TYPE_CHECKING:
    from drivers.imu.can_imu_codec import Decoder as CanDecoder

CHUNK_BYTES = 1 << 16
CHUNK_FRAMES = 3000


def _read_meta(path: Path) -> dict:
    """meta.json of a recording; UsageError (exit 2) naming it if garbled."""
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"recording '{path}': garbled ({exc}); expected the JSON object "
                         "the recorder writes") from None
    if not isinstance(meta, dict):
        raise UsageError(f"recording '{path}': garbled (not a JSON object); expected the "
                         "JSON object the recorder writes")
    return meta


def _rate_of(meta_path: Path, rate: object) -> float:
    """A recording's sample rate; UsageError (exit 2) naming meta.json unless it is a
    positive finite number."""
    if isinstance(rate, (int, float)) and not isinstance(rate, bool) \
            and math.isfinite(rate) and rate > 0:
        return float(rate)
    raise UsageError(f"recording '{meta_path}': rate_hz = {rate!r}; expected a positive "
                     "finite number (Hz)")


class ReplayImu(DecodingImu):
    """Plays ``raw_dir/imu.bin`` (serial) or ``raw_dir/imu.log`` (CAN) back."""

    def __init__(self, raw_dir: str | Path, protocol: str | None = None,
                 rate_hz: float | None = None) -> None:
        self.raw_dir = Path(raw_dir)
        if (self.raw_dir / "raw").is_dir() and not (self.raw_dir / "meta.json").exists():
            self.raw_dir = self.raw_dir / "raw"
        meta_path = self.raw_dir / "meta.json"
        if protocol is None and not meta_path.exists():
            raise UsageError(f"recording '{meta_path}': missing; expected the meta.json "
                             "the recorder writes beside the IMU data (protocol, rate)")
        meta = _read_meta(meta_path) if meta_path.exists() else {}
        self.protocol = str(protocol or meta.get("protocol") or "")
        if not self.protocol:
            raise UsageError(f"recording '{meta_path}': no protocol; expected the "
                             "meta.json the recorder writes")
        self._rate = _rate_of(meta_path, meta.get("rate_hz", 200.0) if rate_hz is None
                              else rate_hz)
        self._decoder: CanDecoder | FramedDecoder
        if self.protocol == "can-imu":
            from drivers.imu import can_imu_codec  # cantools and the DBC: CAN recordings only

            self._path = self.raw_dir / "imu.log"
            self._decoder = can_imu_codec.Decoder(self._rate, int(meta.get("base_id", 0x100)))
        else:
            self._path = self.raw_dir / "imu.bin"
            self._decoder = make_decoder(self.protocol, self._rate)
        self._file: IO[bytes] | None = None
        self._log: CandumpLog | None = None  # CAN recordings

    @property
    def recorded(self) -> bool:
        """Whether the recording holds an IMU data file (a run killed before its IMU
        streamed has none: it replays as no samples)."""
        return self._path.exists()

    def open(self) -> None:
        if self._file is not None or self._log is not None:
            return
        if not self._path.exists():
            raise DeviceNotFound(f"recording '{self._path}': file not found; expected the "
                                 f"raw IMU data of a {self.protocol} run")
        if self.protocol == "can-imu":
            self._log = CandumpLog(self._path)
        else:
            self._file = open(self._path, "rb")  # noqa: SIM115

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
        if self._log is not None:
            self._log.close()
        self._file = None
        self._log = None

    def configure(self, rate_hz: float | None = None) -> float:
        return self._rate

    def read(self, timeout_s: float = 0.5) -> ImuBatch:
        if self._file is None and self._log is None:
            self.open()
        if self._log is not None:
            return self._read_frames(self._log)
        assert self._file is not None and isinstance(self._decoder, FramedDecoder)
        data = self._file.read(CHUNK_BYTES)
        if not data:
            raise EOFError(f"end of recording {self._path}")
        return self._decoder.feed(data)

    def _read_frames(self, log: CandumpLog) -> ImuBatch:
        """The next CHUNK_FRAMES frames of a CAN recording, decoded. A line that holds no
        readable frame counts as a CRC error: the frame it held is lost, and the replay
        says the recording is damaged (bench/replay.py)."""
        assert not isinstance(self._decoder, FramedDecoder)
        before = log.unreadable
        frames = log.read(CHUNK_FRAMES)
        self._decoder.health.crc_errors += log.unreadable - before
        if frames is None:
            raise EOFError(f"end of recording {self._path}")
        return self._decoder.feed_frames(*frames)
