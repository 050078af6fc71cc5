"""CAN frames in blocks: many standard-id classic 8-byte data frames as numpy arrays
(``FrameBlock``), which a block bus (drivers/can_bus.py) moves and the can-imu decoder and
the recorder take as they are, and their python-can Messages where a reader wants those.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import can
import numpy as np


class FrameBlock:
    """Standard-id classic 8-byte data frames as arrays, in bus order: (n,) int64 ids,
    (n, 8) uint8 data, (n,) float64 time stamps, with the channel they came on and
    whether they were received (python-can's ``is_rx``)."""

    __slots__ = ("ids", "data", "stamps", "channel", "is_rx")

    def __init__(self, ids: np.ndarray, data: np.ndarray, stamps: np.ndarray,
                 channel: Any = None, is_rx: bool = True) -> None:
        self.ids, self.data, self.stamps = ids, data, stamps
        self.channel, self.is_rx = channel, is_rx

    def __len__(self) -> int:
        return len(self.ids)

    def messages(self) -> list[can.Message]:
        """The same frames as python-can Messages."""
        return [_frame(i, d, t, self.channel, self.is_rx)
                for i, d, t in zip(self.ids.tolist(), map(bytes, self.data),
                                   self.stamps.tolist())]

    def split(self, n: int) -> tuple[FrameBlock, FrameBlock]:
        """The first ``n`` frames and the rest."""
        head = FrameBlock(self.ids[:n], self.data[:n], self.stamps[:n], self.channel,
                          self.is_rx)
        return head, FrameBlock(self.ids[n:], self.data[n:], self.stamps[n:], self.channel,
                                self.is_rx)

    @staticmethod
    def join(items: Sequence[FrameBlock | can.Message]) -> FrameBlock | None:
        """One block of frames received in a row; None if one of them is not a standard
        8-byte data frame, or they came on different channels (take the Messages)."""
        blocks: list[FrameBlock] = []
        for item in items:
            block = item if isinstance(item, FrameBlock) else _as_block(item)
            if block is None or (blocks and (block.channel != blocks[0].channel
                                             or block.is_rx != blocks[0].is_rx)):
                return None
            blocks.append(block)
        if len(blocks) <= 1:
            return blocks[0] if blocks else None
        return FrameBlock(np.concatenate([b.ids for b in blocks]),
                          np.concatenate([b.data for b in blocks]),
                          np.concatenate([b.stamps for b in blocks]),
                          blocks[0].channel, blocks[0].is_rx)


def _as_block(m: can.Message) -> FrameBlock | None:
    if m.is_extended_id or m.is_remote_frame or m.is_error_frame or m.is_fd \
            or len(m.data) != 8:
        return None
    return FrameBlock(np.array([m.arbitration_id], np.int64),
                      np.frombuffer(bytearray(m.data), np.uint8).reshape(1, 8),
                      np.array([m.timestamp if m.timestamp is not None else np.nan]),
                      m.channel, m.is_rx)


def messages_of(items: Sequence[FrameBlock | can.Message]) -> list[can.Message]:
    """The frames of ``take`` as python-can Messages, in order."""
    out: list[can.Message] = []
    for item in items:
        if isinstance(item, FrameBlock):
            out += item.messages()
        else:
            out.append(item)
    return out


def _frame(arbitration_id: int, data: bytes, timestamp: float, channel: Any,
           is_rx: bool) -> can.Message:
    m = object.__new__(can.Message)
    m.arbitration_id, m.data, m.dlc, m.timestamp = arbitration_id, bytearray(data), 8, timestamp
    m.channel, m.is_rx, m.is_extended_id = channel, is_rx, False
    m.is_remote_frame = m.is_error_frame = m.is_fd = False
    m.bitrate_switch = m.error_state_indicator = False
    return m
