"""The small IMU interface every IMU driver implements, and the sample batch it yields.

Sample ``index`` k is the k-th sample slot since the stream started, counted at the
configured rate (gaps found from the frame counter skip slots). Sample k covers the
interval [k / rate, (k + 1) / rate]; ``time_s`` is the end of that interval, in IMU time.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


class SampleSlots:
    """Samples counted in slots at a rate (``index``, ``rate_hz``): ``time_s`` is the end
    of each slot's interval, in IMU time."""

    index: np.ndarray
    rate_hz: float

    @property
    def time_s(self) -> np.ndarray:
        return (self.index + 1) / self.rate_hz

    def __len__(self) -> int:
        return int(self.index.shape[0])


@dataclass
class ImuBatch(SampleSlots):
    """Decoded samples, increments over each sample interval."""

    index: np.ndarray            # (n,) int64 sample slot
    dtheta_rad: np.ndarray       # (n, 3) delta-angle, r frame
    dv_mps: np.ndarray           # (n, 3) delta-velocity, r frame
    status: np.ndarray           # (n,) uint8, 0x77 all valid
    counter: np.ndarray          # (n,) int, the frame's own counter
    temperature_c: np.ndarray    # (n,) float
    rate_hz: float = 200.0

    def select(self, sel: slice | np.ndarray) -> ImuBatch:
        """The samples picked by ``sel``: a slice (views, no copy), a boolean mask or
        indices (copies)."""
        return ImuBatch(self.index[sel], self.dtheta_rad[sel], self.dv_mps[sel],
                        self.status[sel], self.counter[sel], self.temperature_c[sel],
                        self.rate_hz)

    @classmethod
    def empty(cls, rate_hz: float = 200.0) -> ImuBatch:
        return cls(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)),
                   np.zeros(0, np.uint8), np.zeros(0, np.int64), np.zeros(0), rate_hz)

    @classmethod
    def concat(cls, batches: list[ImuBatch]) -> ImuBatch:
        if not batches:
            return cls.empty()
        return cls(np.concatenate([b.index for b in batches]),
                   np.concatenate([b.dtheta_rad for b in batches]),
                   np.concatenate([b.dv_mps for b in batches]),
                   np.concatenate([b.status for b in batches]),
                   np.concatenate([b.counter for b in batches]),
                   np.concatenate([b.temperature_c for b in batches]),
                   batches[0].rate_hz)


@dataclass
class ImuHealth:
    """Stream health counters (cli.md ``bench imu read``)."""

    frames: int = 0          # frames accepted
    crc_errors: int = 0      # frames rejected by their checksum
    resyncs: int = 0         # times the decoder lost and found the header again
    lost_samples: int = 0    # sample slots with no accepted frame
    invalid_samples: int = 0  # frames accepted whose values are not finite or flagged invalid
    duplicates: int = 0      # frames repeating the counter of the frame before: dropped
    bytes_received: int = 0
    extra: dict = field(default_factory=dict)


class Imu(ABC):
    """An IMU: opened, configured, then read batch by batch in IMU time."""

    protocol: str = ""
    # a source that makes samples on demand (the direct backend) sets its batch size
    # here, and the runner shortens a batch to end at its next event; None: a stream
    batch_samples: int | None = None

    @property
    @abstractmethod
    def rate_hz(self) -> float:
        """The sample rate in use."""

    @abstractmethod
    def open(self) -> None:
        """Open the port or bus. Raises DeviceNotFound naming the port."""

    @abstractmethod
    def close(self) -> None:
        """Release the port. Safe to call twice."""

    @abstractmethod
    def configure(self, rate_hz: float | None = None) -> float:
        """Set the rate where the protocol allows, else take it as stated; return it."""

    @abstractmethod
    def read(self, timeout_s: float = 0.5) -> ImuBatch:
        """Samples decoded so far (maybe none). Raises ImuSilent after ``timeout_s``
        with no byte at all, and EOFError when the stream has ended."""

    @property
    @abstractmethod
    def health(self) -> ImuHealth:
        """Counters since open."""

    def __enter__(self) -> Imu:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def batches(self, timeout_s: float = 0.5) -> Iterator[ImuBatch]:
        """Iterate non-empty batches until the stream ends."""
        while True:
            try:
                batch = self.read(timeout_s)
            except EOFError:
                return
            if len(batch):
                yield batch


class _Decoder(Protocol):
    health: ImuHealth


class DecodingImu(Imu):
    """An IMU whose frames a decoder (``_decoder``) turns into samples at the rate in use
    (``_rate``): both properties come from them."""

    _rate: float
    _decoder: _Decoder

    @property
    def rate_hz(self) -> float:
        return self._rate

    @property
    def health(self) -> ImuHealth:
        return self._decoder.health
