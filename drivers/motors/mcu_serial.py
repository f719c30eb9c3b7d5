"""The motor MCU over a UART / USB serial port (pyserial), with firmware_proto's COBS framing.

``motors: {backend: mcu_serial, port: /dev/ttyACM0, baud: 115200}``. A pulled USB adapter makes
the read fail at once: the link is reported down, and the driver reopens the port with backoff
(use a stable path such as /dev/serial/by-id/... so the replugged adapter is found again).
The port stays claimed for the whole session (:func:`drivers.devlock.claim_serial`): while the
link reconnects, a probe or a second robotnav is refused as it is while the port is open.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Sequence

import serial

from drivers.devlock import DeviceBusy, FileLock, claim_serial, open_serial
from drivers.motors.mcu_driver import McuDriver, McuLinkParams, PortBusy
from firmware_proto.catalog import catalog
from firmware_proto.framing import Deframer, encode_frame
from firmware_proto.link import LinkDown, Transport
from robotnav.core.configschema import param
from robotnav.core.errors import DeviceError

log = logging.getLogger(__name__)


class SerialTransport(Transport):
    """Frames to and from one serial port; bad frames are counted through ``count``."""

    def __init__(self, port: str, baud: int, count=None) -> None:
        self.port, self.baud = port, int(baud)
        self.name = f"{port} @ {self.baud} baud"
        self._count = count or (lambda name, n=1: None)
        self._lengths = catalog().lengths
        self._ser: serial.Serial | None = None
        self._deframer = Deframer(self._lengths, on_error=lambda kind: self._count(f"{kind}_errors"))
        self._seq = 0
        self._lost_seen = 0
        self._claim: FileLock | None = None
        self._unclaimable = False  # the lock file could not be made: the port's own lock only

    def connect(self) -> None:
        self.disconnect()
        try:  # locked for this process: a second robotnav or probe is refused, naming the holder
            self._hold_claim()
            ser = open_serial("motors", self.port, baudrate=self.baud, timeout=0.01, write_timeout=0.1)
            ser.reset_input_buffer()  # what queued up while nobody listened is stale
        except DeviceBusy as e:
            raise PortBusy(e) from None
        except (serial.SerialException, OSError, ValueError) as e:
            raise LinkDown(f"cannot open {self.port}: {e}") from None
        self._ser = ser
        self._deframer.resync()
        self._lost_seen = self._deframer.lost_frames

    def _hold_claim(self) -> None:
        """The session's claim on the port, taken at the first connect; DeviceBusy if another
        process has it. A lock file that cannot be made leaves the port's own lock only."""
        if self._claim is not None or self._unclaimable:
            return
        try:
            self._claim = claim_serial("motors", self.port)
        except DeviceBusy:
            raise
        except DeviceError as e:
            self._unclaimable = True
            log.warning("%s; the port is locked only while it is open", e)

    def disconnect(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # a vanished device
                pass

    def release(self) -> None:
        self.disconnect()
        claim, self._claim, self._unclaimable = self._claim, None, False
        if claim is not None:
            claim.release()

    def send(self, messages: Sequence[tuple[int, bytes]]) -> None:
        ser = self._ser
        if ser is None:
            raise LinkDown(f"{self.port} is not open")
        wire = encode_frame(self._seq, messages, self._lengths)
        self._seq = (self._seq + 1) & 0xFF
        try:
            ser.write(wire)
        except serial.SerialTimeoutException:
            raise LinkDown(f"{self.port}: write timed out (flow control stuck?)") from None
        except (serial.SerialException, OSError, TypeError, AttributeError) as e:
            raise LinkDown(f"{self.port}: write failed: {e}") from None

    def receive(self, timeout_s: float) -> list[tuple[int, bytes]]:
        ser = self._ser
        if ser is None:
            raise LinkDown(f"{self.port} is not open")
        try:
            if ser.timeout != timeout_s:
                ser.timeout = timeout_s
            data = ser.read(max(1, ser.in_waiting))
        except (serial.SerialException, OSError, TypeError, AttributeError) as e:
            raise LinkDown(f"{self.port}: read failed: {e}") from None
        if not data:
            return []
        self._count("bytes_read", len(data))
        frames = self._deframer.feed(data)
        if frames:
            self._count("frames", len(frames))
        lost = self._deframer.lost_frames - self._lost_seen
        if lost:
            self._lost_seen += lost
            self._count("lost_frames", lost)
        return [m for f in frames for m in f.messages]


class McuSerial(McuDriver):
    """The motor MCU on a serial port."""

    @dataclasses.dataclass(frozen=True)
    class Params(McuLinkParams):
        port: str = "/dev/ttyACM0"
        baud: int = param(115200, ge=9600, le=4_000_000)

    params: Params

    def _make_transport(self) -> Transport:
        return SerialTransport(self.params.port, self.params.baud, count=self.count)
