"""Robotiq FT 300 driver: pyserial port, pymodbus RTU for the registers, a stream reader thread.

``Ft300(port).open()`` configures the link (19200 8N1, slave 9), reads the identification
registers, starts stream mode (0x0200 -> register 410) and starts a thread that parses frames
(:class:`FrameParser`) and keeps the latest one with its arrival time (``time.monotonic``).
``close()`` stops the stream cleanly (the 0xFF run, then a Modbus read must answer). When the
adapter disappears (a read or write fails), the thread re-opens the port every
``reconnect_period_s`` and restarts the stream; ``reconnects`` counts the successes.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import serial
from pymodbus.client import ModbusSerialClient
from pymodbus.exceptions import ModbusException

from ..errors import WplError
from . import ft300_protocol as P

# pymodbus logs every failed open while the adapter is unplugged; the driver reports its own
# state (``connected``, ``last_error``, ``reconnects``), so only pymodbus's criticals pass.
logging.getLogger("pymodbus.logging").setLevel(logging.CRITICAL)

#: seconds ``close`` waits for the reader thread (it reads with a 5 ms timeout, so it ends within one)
READER_JOIN_TIMEOUT_S = 2.0


class Ft300Error(WplError, RuntimeError):
    """The FT 300 did not answer as its protocol says (names the port and the step)."""


@dataclass(frozen=True)
class Sample:
    """The latest frame, tare removed, and when it arrived (``time.monotonic()`` s)."""

    force_N: tuple[float, float, float]
    moment_N_m: tuple[float, float, float]
    arrival_s: float


class Ft300:
    def __init__(
        self, port: str, slave: int = P.SLAVE_ID, timeout_s: float = 0.5, reconnect_period_s: float = 0.2
    ) -> None:
        self.port, self.slave, self.timeout_s = port, int(slave), float(timeout_s)
        self.reconnect_period_s = float(reconnect_period_s)
        self.identification: dict[str, object] = {}
        self.parser = P.FrameParser()
        self.reconnects = 0
        self.disconnects = 0
        self.connected = False
        self.last_error: str | None = None
        self._client: ModbusSerialClient | None = None
        self._lock = threading.Lock()
        self._latest: Sample | None = None
        self._raw: P.Frame | None = None
        self._tare_counts = (0,) * 6
        self._arrivals: deque[float] = deque(maxlen=201)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._failure: str | None = None

    # -- Modbus ---------------------------------------------------------------------------
    def _connect(self) -> None:
        client = ModbusSerialClient(
            self.port,
            baudrate=P.BAUDRATE,
            bytesize=P.BYTESIZE,
            parity=P.PARITY,
            stopbits=P.STOPBITS,
            timeout=self.timeout_s,
            retries=1,
        )
        if not client.connect():
            raise Ft300Error(f"FT300 at {self.port}: cannot open the serial port (19200 8N1)")
        self._client = client

    def _modbus(self) -> ModbusSerialClient:
        """The open Modbus client; AttributeError when there is none (before ``open``, or dropped)."""
        if self._client is None:
            raise AttributeError(f"FT300 at {self.port}: no open Modbus client")
        return self._client

    def _read(self, address: int, count: int) -> list[int]:
        try:
            rr = self._modbus().read_holding_registers(address, count=count, device_id=self.slave)
        except ModbusException as exc:
            raise Ft300Error(f"FT300 at {self.port}: reading register {address} (slave {self.slave}): {exc}") from None
        if rr.isError():
            raise Ft300Error(f"FT300 at {self.port}: register {address} answered with an error: {rr}")
        return list(rr.registers)

    def _write(self, address: int, values: list[int]) -> None:
        try:
            rr = self._modbus().write_registers(address, values, device_id=self.slave)
        except ModbusException as exc:
            raise Ft300Error(f"FT300 at {self.port}: writing register {address} (slave {self.slave}): {exc}") from None
        if rr.isError():
            raise Ft300Error(f"FT300 at {self.port}: writing register {address} answered with an error: {rr}")

    def _read_identification(self) -> dict[str, object]:
        fw = self._read(P.REG_FIRMWARE, P.FIRMWARE_COUNT)
        sn = self._read(P.REG_SERIAL, P.SERIAL_COUNT)
        year = self._read(P.REG_YEAR, 1)
        text = b"".join(r.to_bytes(2, "big") for r in fw).rstrip(b"\x00").decode("ascii", "replace")
        return {"firmware": text, "serial_number": (sn[0] << 16) | sn[1], "production_year": year[0]}

    def poll_counts(self) -> list[int]:
        """Registers 180-185 (Modbus mode only: before ``open`` starts the stream or after ``close``)."""
        return [r - 0x10000 if r >= 0x8000 else r for r in self._read(P.REG_FORCES, 6)]

    def _start(self) -> None:
        self._connect()
        self._send_stop_run()  # a sensor still streaming (e.g. after an unplug) answers Modbus again
        self.identification = self._read_identification()
        self._write(P.REG_STREAM, [P.STREAM_START])
        self.connected = True

    def _send_stop_run(self) -> None:
        """The 0xFF run that ends stream mode: 50 bytes, repeated for 0.5 s, then flush."""
        ser: Any = self._modbus().socket  # the pyserial port (untyped)
        ser.write_timeout = self.timeout_s  # a port nobody reads (a stalled device) cannot hold a write
        end = time.monotonic() + P.STOP_DURATION_S
        while time.monotonic() < end:
            ser.write(bytes([P.STOP_BYTE]) * P.STOP_RUN_BYTES)
            time.sleep(0.05)
        time.sleep(0.02)
        ser.reset_input_buffer()

    # -- life cycle -----------------------------------------------------------------------
    def open(self) -> Ft300:
        """Configure, identify, start streaming and start the reader thread."""
        self._start()
        self._stop.clear()
        self._thread = threading.Thread(target=self._guarded_run, name=f"ft300-{self.port}", daemon=True)
        self._thread.start()
        return self

    def child_failure(self) -> str | None:
        """Why the reader thread ended while the driver is open (None while it runs or after ``close``)."""
        t = self._thread
        if t is None or self._stop.is_set() or t.is_alive():
            return None
        return f"the FT300 reader thread at {self.port} ended: {self._failure or 'no error recorded'}"

    def close(self) -> None:
        """Stop the reader, end stream mode cleanly (checked by a Modbus read) and close the port.

        Bounded whatever the device does: the reader's join (:data:`READER_JOIN_TIMEOUT_S`), the
        0xFF run (0.5 s, each write at most ``timeout_s``), the Modbus read (``timeout_s``, one retry);
        a device that does not answer is recorded in ``last_error``, not raised."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=READER_JOIN_TIMEOUT_S)
            self._thread = None
        if self._client is not None and self.connected:
            try:
                self._send_stop_run()
                self.poll_counts()  # answers only once the stream has stopped
            except (OSError, serial.SerialException, Ft300Error, AttributeError) as exc:
                self.last_error = f"stop: {exc}"
            finally:
                self._drop()
        elif self._client is not None:
            self._drop()

    def _drop(self) -> None:
        self.connected = False
        try:
            if self._client is not None:
                self._client.close()
        except Exception:  # a vanished device may fail to close; the port is gone either way
            pass
        self._client = None

    def _guarded_run(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # recorded for child_failure: the reader's end is not silent
            self._failure = f"{type(exc).__name__}: {exc}"
            raise

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.connected:
                try:
                    self._start()
                    self.reconnects += 1
                except (Ft300Error, OSError, serial.SerialException) as exc:
                    self.last_error = str(exc)
                    if self._client is not None:
                        self._drop()
                    self._stop.wait(self.reconnect_period_s)
                    continue
            try:
                ser: Any = self._modbus().socket  # AttributeError when a close() dropped the client
                ser.timeout = 0.005
                data = ser.read(max(1, ser.in_waiting))
            except (OSError, serial.SerialException, TypeError, AttributeError) as exc:
                self.last_error = f"read: {exc}"
                self.disconnects += 1
                self._drop()
                continue
            if data:
                now = time.monotonic()
                frames = self.parser.feed(data)
                if frames:
                    self._publish(frames[-1], now, len(frames))

    def _publish(self, frame: P.Frame, now: float, n: int) -> None:
        tare = self._tare_counts
        counts = [c - t for c, t in zip(frame.counts, tare)]
        sample = Sample(
            P.scaled3(counts[:3], P.FORCE_PER_COUNT_N),
            P.scaled3(counts[3:], P.MOMENT_PER_COUNT_N_M),
            now,
        )
        with self._lock:
            self._latest = sample
            self._raw = frame
            for _ in range(n):
                self._arrivals.append(now)

    # -- readings -------------------------------------------------------------------------
    def latest(self) -> Sample | None:
        with self._lock:
            return self._latest

    def age_s(self, now: float | None = None) -> float:
        """Seconds since the latest frame arrived (inf before the first)."""
        s = self.latest()
        return float("inf") if s is None else (time.monotonic() if now is None else now) - s.arrival_s

    def rate_Hz(self) -> float:
        """Frames per second over the last (up to) 200 frames; 0 before two frames."""
        with self._lock:
            a = list(self._arrivals)
        if len(a) < 2 or a[-1] <= a[0]:
            return 0.0
        return (len(a) - 1) / (a[-1] - a[0])

    def tare(self) -> None:
        """Zero the readings at the latest raw frame (the handle unloaded)."""
        with self._lock:
            raw = self._raw
            if raw is None:
                raise Ft300Error(f"FT300 at {self.port}: tare before the first frame")
            self._tare_counts = raw.counts

    def untare(self) -> None:
        with self._lock:
            self._tare_counts = (0,) * 6

    def wait_frame(self, timeout_s: float = 2.0) -> Sample:
        """Block until a frame has arrived; Ft300Error after ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            s = self.latest()
            if s is not None:
                return s
            time.sleep(0.002)
        raise Ft300Error(f"FT300 at {self.port}: no stream frame within {timeout_s} s")
