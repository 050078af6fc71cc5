"""Table-driven CRCs, vectorised over many frames at once with numpy.

CRC-32/MPEG-2 (poly 0x04C11DB7, init 0xFFFFFFFF, no reflection, xorout 0) checks the
kvh1750 and stim300 frames; CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF) checks
each can-imu frame. The batch functions take a (n_frames, n_bytes) uint8 array and walk
the byte columns, so the Python loop runs n_bytes times, not n_frames times.
"""

from __future__ import annotations

import numpy as np


def _table32(poly: int) -> np.ndarray:
    table = np.zeros(256, dtype=np.uint32)
    for i in range(256):
        c = i << 24
        for _ in range(8):
            c = ((c << 1) ^ poly) if c & 0x80000000 else (c << 1)
            c &= 0xFFFFFFFF
        table[i] = c
    return table


def _table8(poly: int) -> np.ndarray:
    table = np.zeros(256, dtype=np.uint8)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ poly) if c & 0x80 else (c << 1)
            c &= 0xFF
        table[i] = c
    return table


_T32 = _table32(0x04C11DB7)
CRC32_MPEG2_TABLE = _T32  # for compiled users (drivers/imu/frame_scan.py)


def _zero_bytes(register: np.ndarray, n_bytes: int) -> np.ndarray:
    """Advance CRC registers through ``n_bytes`` zero bytes."""
    r = register.astype(np.uint32)
    for _ in range(n_bytes):
        r = (r << np.uint32(8)) ^ _T32[r >> np.uint32(24)]
    return r


# Feeding a 32-bit word w into register c gives advance4(c ^ w), and advance4 is linear,
# so it splits into two 65536-entry tables for the high and low half-words.
_HALF = np.arange(65536, dtype=np.uint32)
_W_HI = _zero_bytes(_HALF << np.uint32(16), 4)
_W_LO = _zero_bytes(_HALF, 4)
_T8 = _table8(0x1D)
CRC8_SAE_J1850_TABLE = _T8  # for compiled users (drivers/imu/can_imu_codec.py)


def crc32_mpeg2(data: bytes | bytearray | memoryview) -> int:
    """CRC-32/MPEG-2 of one byte string (the reference, byte at a time)."""
    crc = 0xFFFFFFFF
    for byte in bytes(data):
        crc = ((crc << 8) & 0xFFFFFFFF) ^ int(_T32[((crc >> 24) ^ byte) & 0xFF])
    return crc


def crc32_mpeg2_rows(frames: np.ndarray) -> np.ndarray:
    """CRC-32/MPEG-2 of every row of a (n, m) uint8 array, as (n,) uint32."""
    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    n, m = frames.shape
    crc = np.full(n, 0xFFFFFFFF, dtype=np.uint32)
    n_words = m // 4
    if n_words:
        words = frames[:, :4 * n_words].view(">u4").astype(np.uint32).T.copy()
        for w in words:
            x = crc ^ w
            crc = _W_HI.take(x >> np.uint32(16)) ^ _W_LO.take(x & np.uint32(0xFFFF))
    for j in range(4 * n_words, m):
        crc = (crc << np.uint32(8)) ^ _T32[(crc >> np.uint32(24)) ^ frames[:, j]]
    return crc


def crc8_sae_j1850(data: bytes | bytearray) -> int:
    """CRC-8/SAE-J1850 of one byte string (check value 0x4B for b"123456789")."""
    crc = 0xFF
    for byte in bytes(data):
        crc = int(_T8[crc ^ byte])
    return crc ^ 0xFF
