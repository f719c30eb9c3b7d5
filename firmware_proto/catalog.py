"""The message catalogue: ``robotnav.dbc``, read by cantools, for both transports.

The DBC file is the single source of every message's code, length, field widths and scaling. On
CAN a message of code ``c`` to or from node ``n`` has the 11-bit ID ``(c << 4) | n``; the DBC lists
node 0. On the serial link the same payload travels after a one-byte code (see ``framing``).
Values are little-endian (DBC ``@1``); the firmware works in raw integers, the host in SI units.
"""

from __future__ import annotations

import functools
import pathlib
from typing import TYPE_CHECKING, Any, Mapping, cast

if TYPE_CHECKING:  # cantools is imported when a catalogue is loaded: importing a driver stays cheap
    import cantools

DBC_PATH = pathlib.Path(__file__).with_name("robotnav.dbc")

NODE_BITS = 4
MAX_NODE_ID = (1 << NODE_BITS) - 1
MAX_CODE = 0x7F

WHEEL_MESSAGES = ("WHEEL_FL", "WHEEL_FR", "WHEEL_RL", "WHEEL_RR")  # drivers' WHEEL_ORDER
FAULTS = ("watchdog", "overcurrent", "undervoltage", "estop", "driver", "encoder")  # STATUS bits 0..5
# faults that keep the drive disabled until cleared (undervoltage clears itself when the battery
# recovers; watchdog clears on the next valid command)
LATCHED_FAULTS = frozenset({"overcurrent", "estop", "driver", "encoder"})
BLOCKING_FAULTS = LATCHED_FAULTS | {"undervoltage"}


class Catalog:
    """Codes, lengths, encoding and decoding of every message in the DBC."""

    def __init__(self, db: cantools.database.can.Database) -> None:
        from cantools.database.errors import DecodeError, EncodeError

        self._decode_error, self._encode_error = DecodeError, EncodeError
        self.db = db
        self._by_code = {}
        for m in db.messages:
            if m.frame_id & MAX_NODE_ID:
                raise ValueError(f"{m.name}: DBC frame id {m.frame_id:#x} must be for node 0")
            self._by_code[m.frame_id >> NODE_BITS] = m
        self._by_name = {m.name: m for m in db.messages}
        self._codes = {m.name: m.frame_id >> NODE_BITS for m in db.messages}
        self.lengths = {c: m.length for c, m in self._by_code.items()}
        if db.dbc is None:
            raise ValueError("the DBC has no attributes (ProtocolVersion)")
        self.protocol_version = int(db.dbc.attributes["ProtocolVersion"].value)
        self.param_ids = self._choices("PARAM_SET", "param_id")
        self.result_codes = self._choices("PARAM_ACK", "result")
        self.results = {v: k for k, v in self.result_codes.items()}
        self.mode_codes = self._choices("STATUS", "mode")
        self.modes = {v: k for k, v in self.mode_codes.items()}
        self.estop_reasons = self._choices("ESTOP", "reason")

    def _choices(self, msg: str, sig: str) -> dict[str, int]:
        choices: Mapping[Any, Any] = self._by_name[msg].get_signal_by_name(sig).choices or {}
        return {str(name): int(value) for value, name in choices.items()}

    # lookup --------------------------------------------------------------------------------
    def names(self) -> list[str]:
        return [m.name for m in self.db.messages]

    def code(self, name: str) -> int:
        try:
            return self._codes[name]
        except KeyError:
            raise KeyError(f"unknown message {name!r} (known: {', '.join(self._codes)})") from None

    def name(self, code: int) -> str:
        return self._by_code[code].name

    def knows(self, code: int) -> bool:
        return code in self._by_code

    def message(self, name_or_code: str | int):
        if isinstance(name_or_code, int):
            return self._by_code[name_or_code]
        return self._by_name[name_or_code]

    def signal_names(self, name_or_code: str | int) -> list[str]:
        return [s.name for s in self.message(name_or_code).signals]

    # payloads ------------------------------------------------------------------------------
    def encode(self, name_or_code: str | int, signals: Mapping[str, float], *, scaling: bool = True) -> bytes:
        """The payload of one message; every signal is required and must be in its range."""
        msg = self.message(name_or_code)
        try:
            return bytes(msg.encode(dict(signals), scaling=scaling, padding=False, strict=True))
        except (self._encode_error, KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{msg.name}: cannot encode {dict(signals)!r}: {e}") from None

    def decode(self, code: int, payload: bytes, *, scaling: bool = True) -> dict[str, float | int]:
        """Signals of one payload (choice signals as numbers); ValueError if the length is wrong."""
        msg = self._by_code.get(code)
        if msg is None:
            raise ValueError(f"unknown message code {code:#x}")
        if len(payload) != msg.length:
            raise ValueError(f"{msg.name}: payload of {len(payload)} bytes, expected {msg.length}")
        try:
            # one frame, choices as numbers: a flat name -> number dict (cantools' return type
            # also covers multiplexed containers, which this catalogue has none of)
            return cast(dict[str, float | int], msg.decode(payload, decode_choices=False, scaling=scaling))
        except self._decode_error as e:  # pragma: no cover - lengths are checked above
            raise ValueError(f"{msg.name}: {e}") from None

    # CAN IDs -------------------------------------------------------------------------------
    def can_id(self, name_or_code: str | int, node_id: int) -> int:
        code = self.code(name_or_code) if isinstance(name_or_code, str) else int(name_or_code)
        if not 0 <= node_id <= MAX_NODE_ID:
            raise ValueError(f"node id {node_id} outside 0..{MAX_NODE_ID}")
        return (code << NODE_BITS) | node_id

    @staticmethod
    def split_can_id(can_id: int) -> tuple[int, int]:
        """(code, node_id) of an 11-bit ID."""
        return can_id >> NODE_BITS, can_id & MAX_NODE_ID

    def dbc_for_node(self, node_id: int) -> str:
        """The DBC text with every frame id moved to ``node_id`` (for candump/SavvyCAN)."""
        db = _load_dbc()
        for m in db.messages:
            m.frame_id = self.can_id(m.frame_id >> NODE_BITS, node_id)
        db.refresh()
        return db.as_dbc_string()


@functools.cache
def catalog() -> Catalog:
    """The catalogue of ``robotnav.dbc`` (loaded once; immutable)."""
    return Catalog(_load_dbc())


def _load_dbc() -> cantools.database.can.Database:
    import cantools

    db = cantools.database.load_file(str(DBC_PATH))
    if not isinstance(db, cantools.database.can.Database):  # a .dbc always loads as a CAN database
        raise TypeError(f"{DBC_PATH}: not a CAN database")
    return db


def fault_names(signals: Mapping[str, float], prefix: str = "fault_") -> frozenset[str]:
    """The set fault bits of a decoded STATUS (or CLEAR_FAULT with ``prefix="clear_"``)."""
    return frozenset(f for f in FAULTS if signals.get(prefix + f))


def fault_signals(names, prefix: str = "clear_") -> dict[str, int]:
    """Bit signals for a set of fault names (unknown names raise ValueError)."""
    names = set(names)
    unknown = names - set(FAULTS)
    if unknown:
        raise ValueError(f"unknown fault(s) {sorted(unknown)}; known: {', '.join(FAULTS)}")
    return {prefix + f: int(f in names) for f in FAULTS}
