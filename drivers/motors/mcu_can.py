"""The motor MCU on a CAN bus (python-can: socketcan with an MCP2515 HAT or candleLight, slcan).

``motors: {backend: mcu_can, interface: socketcan, channel: can0, node_id: 0}``. The IDs are
``(code << 4) | node_id`` (firmware_proto/README.md). Failure modes handled here:

* the Notifier's receive thread died (``notifier.exception`` is set): link down, bus reopened;
* ``send`` raising ``CanOperationError``: counted; three in a row is link down;
* ENOBUFS from socketcan (the TX queue fills when no node acknowledges, e.g. the MCU is off or
  the bus is unterminated): link down at once, with a hint.
"""

from __future__ import annotations

import dataclasses
import errno
import threading
import time
from typing import Any, Callable, Literal, Sequence

import can

from drivers.motors.mcu_driver import McuDriver, McuLinkParams
from firmware_proto.catalog import MAX_NODE_ID, catalog
from firmware_proto.link import LinkDown, Transport
from robotnav.core.configschema import param

MAX_CONSECUTIVE_SEND_ERRORS = 3


class _Inbox(can.BufferedReader):
    """A BufferedReader that takes the Notifier's receive errors (the Notifier records them in
    ``notifier.exception``; the link thread reports the link down and reopens the bus) instead of
    letting the thread die with a traceback, and keeps it from spinning meanwhile."""

    def on_error(self, exc: Exception) -> None:
        time.sleep(0.01)


class CanTransport(Transport):
    """Catalogue messages as standard CAN frames to and from one node."""

    def __init__(self, interface: str, channel: str, node_id: int, bitrate: int | None = None,
                 count=None, bus_factory: Callable[[], can.BusABC] | None = None) -> None:
        self.interface, self.channel, self.node_id, self.bitrate = interface, channel, int(node_id), bitrate
        self.name = f"CAN {interface}:{channel} node {node_id}"
        self._count = count or (lambda name, n=1: None)
        self._factory = bus_factory or self._default_bus
        self._cat = catalog()
        self._bus: can.BusABC | None = None
        self._notifier: can.Notifier | None = None
        self._reader: can.BufferedReader | None = None
        self._send_errors = 0

    def _default_bus(self) -> can.BusABC:
        kwargs: dict[str, Any] = {"bitrate": self.bitrate} if self.interface == "slcan" and self.bitrate else {}
        return can.Bus(interface=self.interface, channel=self.channel, receive_own_messages=False, **kwargs)

    def connect(self) -> None:
        self.disconnect()
        try:
            bus = self._factory()
        except (can.CanError, OSError, ValueError, ImportError) as e:
            raise LinkDown(f"cannot open {self.name}: {e}") from None
        try:
            bus.set_filters([{"can_id": self.node_id, "can_mask": MAX_NODE_ID, "extended": False}])
            reader = _Inbox()
            self._notifier = can.Notifier(bus, [reader], timeout=0.02)
        except (can.CanError, OSError, ValueError) as e:
            bus.shutdown()
            raise LinkDown(f"cannot listen on {self.name}: {e}") from None
        self._bus, self._reader = bus, reader
        self._send_errors = 0

    def disconnect(self) -> None:
        notifier, bus = self._notifier, self._bus
        self._notifier = self._bus = self._reader = None
        if notifier is not None:
            try:
                notifier.stop(timeout=1.0)
            except Exception:  # the thread may be dead already
                pass
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # a vanished adapter
                pass

    def threads(self) -> list[threading.Thread]:
        readers = getattr(self._notifier, "_readers", []) if self._notifier is not None else []
        return [t for t in readers if isinstance(t, threading.Thread)]

    def send(self, messages: Sequence[tuple[int, bytes]]) -> None:
        bus = self._bus
        if bus is None:
            raise LinkDown(f"{self.name} is not open")
        for code, payload in messages:
            msg = can.Message(arbitration_id=self._cat.can_id(code, self.node_id), data=payload,
                              is_extended_id=False)
            try:
                bus.send(msg, timeout=0.01)
                self._send_errors = 0
            except (can.CanError, OSError) as e:
                code_ = getattr(e, "error_code", None) or getattr(e, "errno", None)
                if code_ == errno.ENOBUFS:
                    raise LinkDown(f"{self.name}: transmit queue full (ENOBUFS): no node acknowledges "
                                   "- is the MCU powered, the bus terminated, the bitrate right?") from None
                self._count("send_errors")
                self._send_errors += 1
                if self._send_errors >= MAX_CONSECUTIVE_SEND_ERRORS:
                    raise LinkDown(f"{self.name}: {self._send_errors} sends failed in a row: {e}") from None

    def receive(self, timeout_s: float) -> list[tuple[int, bytes]]:
        notifier, reader = self._notifier, self._reader
        if notifier is None or reader is None:
            raise LinkDown(f"{self.name} is not open")
        if notifier.exception is not None:
            e = notifier.exception
            raise LinkDown(f"{self.name}: receive thread failed: {type(e).__name__}: {e}")
        if not all(t.is_alive() for t in self.threads()):
            raise LinkDown(f"{self.name}: receive thread died")
        out: list[tuple[int, bytes]] = []
        msg = reader.get_message(timeout_s)
        while msg is not None:
            self._accept(msg, out)
            msg = reader.get_message(0)
        if out:
            self._count("frames", len(out))
        return out

    def _accept(self, msg: can.Message, out: list) -> None:
        if msg.is_error_frame:
            self._count("can_error_frames")
            return
        if msg.is_extended_id or msg.is_remote_frame:
            return
        code, node = self._cat.split_can_id(msg.arbitration_id)
        if node != self.node_id:
            return
        n = self._cat.lengths.get(code)
        if n is None:
            self._count("unknown_code_errors")
        elif len(msg.data) != n:
            self._count("bad_length_errors")
        else:
            out.append((code, bytes(msg.data)))


class McuCan(McuDriver):
    """The motor MCU as a node on a CAN bus."""

    @dataclasses.dataclass(frozen=True)
    class Params(McuLinkParams):
        interface: Literal["socketcan", "virtual", "slcan"] = "socketcan"
        channel: str = "can0"
        node_id: int = param(0, ge=0, le=MAX_NODE_ID)
        bitrate: int = param(500000, ge=10_000, le=1_000_000, doc="slcan only; socketcan's is set with `ip link`")
        # CAN has no byte errors to ride out, and a pulled cable or bus-off shows only as silence
        link_timeout_s: float = param(0.06, ge=0.005, le=10.0, doc="no data for this long: link down")

    params: Params

    def _make_transport(self) -> Transport:
        p = self.params
        return CanTransport(p.interface, p.channel, p.node_id, p.bitrate, count=self.count,
                            bus_factory=self.deps.can_bus_factory)
