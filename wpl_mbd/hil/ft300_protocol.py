"""Robotiq FT 300 wire facts (docs/hil.md, "FT300") and the stream-frame parser.

Stream frame (16 bytes, 100 Hz): ``0x20 0x4E``, Fx Fy Fz Mx My Mz as little-endian int16
(forces / 100 N, moments / 1000 N m), CRC-16/MODBUS over bytes 0-13, low byte first. The CRC
is pymodbus's (``FramerRTU.compute_CRC``), not ours.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

from pymodbus.framer.rtu import FramerRTU

BAUDRATE, BYTESIZE, PARITY, STOPBITS = 19200, 8, "N", 1
SLAVE_ID = 9
REG_FORCES = 180  # 180-185: Fx, Fy, Fz, Mx, My, Mz (int16, polled)
REG_STREAM = 410  # write 0x0200 (function 16) to start stream mode
STREAM_START = 0x0200
REG_FIRMWARE, FIRMWARE_COUNT = 500, 3  # firmware version (3 registers, read as text)
REG_SERIAL, SERIAL_COUNT = 510, 2  # serial number (2 registers, read as a 32-bit number)
REG_YEAR = 514  # production year
START = b"\x20\x4e"
FRAME_LEN = 16
FORCE_PER_COUNT_N = 0.01
MOMENT_PER_COUNT_N_M = 0.001
STOP_BYTE, STOP_RUN_BYTES, STOP_DURATION_S = 0xFF, 50, 0.5
RATE_HZ = 100.0


def crc16_modbus(data: bytes | bytearray) -> bytes:
    """CRC-16/MODBUS of ``data`` as the two bytes sent on the wire (low byte first)."""
    return FramerRTU.compute_CRC(bytes(data)).to_bytes(2, "big")  # pymodbus returns it byte-swapped


def scaled3(counts: Sequence[int], per_count: float) -> tuple[float, float, float]:
    """Three counts (Fx Fy Fz, or Mx My Mz) in SI units."""
    x, y, z = counts
    return x * per_count, y * per_count, z * per_count


@dataclass(frozen=True)
class Frame:
    """One stream frame: raw counts and SI values."""

    counts: tuple[int, int, int, int, int, int]

    @property
    def force_N(self) -> tuple[float, float, float]:
        return scaled3(self.counts[:3], FORCE_PER_COUNT_N)

    @property
    def moment_N_m(self) -> tuple[float, float, float]:
        return scaled3(self.counts[3:], MOMENT_PER_COUNT_N_M)


def encode_frame(counts) -> bytes:
    """The simulator's encoder (tests build their frames independently)."""
    body = START + struct.pack("<6h", *counts)
    return body + crc16_modbus(body)


class FrameParser:
    """Finds frames in a byte stream: resynchronises on ``START`` and checks every CRC.

    A candidate starting with ``START`` whose CRC fails is dropped by one byte only (the start
    bytes can occur inside data, so the real frame may begin later). It counts as a bad frame
    once a valid frame starts exactly 16 bytes after it (or after a chain of such candidates):
    then it was a whole frame with a wrong CRC, not a start pair inside data. Every dropped
    byte counts in ``skipped_bytes``.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.good_frames = 0
        self.bad_crc_frames = 0
        self.skipped_bytes = 0
        self._pos = 0  # stream offset of the buffer's first byte
        self._failed: set[int] = set()  # stream offsets of candidates whose CRC failed

    def _consume(self, n: int) -> None:
        del self._buf[:n]
        self.skipped_bytes += n
        self._pos += n

    def feed(self, data: bytes) -> list[Frame]:
        """Frames completed by ``data`` (in order)."""
        self._buf += data
        out: list[Frame] = []
        buf = self._buf
        while True:
            i = buf.find(START)
            if i < 0:  # keep a trailing 0x20: it may be the first start byte
                keep = 1 if buf[-1:] == START[:1] else 0
                self._consume(len(buf) - keep)
                return out
            if i > 0:
                self._consume(i)
            if len(buf) < FRAME_LEN:
                return out
            if bytes(buf[14:16]) == crc16_modbus(buf[:14]):
                out.append(Frame(struct.unpack_from("<6h", buf, 2)))
                self.good_frames += 1
                back = self._pos - FRAME_LEN
                while back in self._failed:
                    self.bad_crc_frames += 1
                    back -= FRAME_LEN
                self._failed.clear()
                del buf[:FRAME_LEN]
                self._pos += FRAME_LEN
            else:
                self._failed.add(self._pos)
                if len(self._failed) > 64:  # a long run without a valid frame: forget the oldest
                    self._failed.discard(min(self._failed))
                self._consume(1)
