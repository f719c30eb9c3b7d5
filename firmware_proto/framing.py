"""Serial framing: COBS, a 0x00 delimiter, CRC-16/CCITT-FALSE and a sequence number.

A frame carries one or more catalogue messages::

    raw  = seq(u8) { code(u8) payload(length of code) }+ crc16(u16, little-endian)
    wire = COBS(raw) 0x00

The CRC (poly 0x1021, init 0xFFFF, no reflection, no final xor; check value 0x29B1 for
b"123456789") covers ``seq`` and the messages. The receiver rejects, counts and drops a frame
that is too long, fails COBS, is too short, fails the CRC, names an unknown code or does not end
exactly at a message boundary, in that order (the C codec checks in the same order). Nothing of a
rejected frame is used. Empty frames (two delimiters in a row) are ignored.
"""

from __future__ import annotations

import binascii
import collections
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

from cobs import cobs

MAX_RAW = 64  # seq + messages + crc, before COBS
MAX_WIRE = MAX_RAW + 1  # COBS adds one byte per 254 (frames here are shorter); delimiter excluded
MIN_RAW = 1 + 1 + 2  # seq, a code, the CRC (a payload is checked against the code's length)

ERRORS = ("oversize", "cobs", "short", "crc", "unknown_code", "bad_length")


def crc16(data: bytes, value: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (binascii.crc_hqx is exactly this with init 0xFFFF)."""
    return binascii.crc_hqx(data, value)


@dataclass(frozen=True)
class Frame:
    seq: int
    messages: tuple[tuple[int, bytes], ...]  # (code, payload)


class FrameError(ValueError):
    def __init__(self, kind: str, detail: str = "") -> None:
        super().__init__(f"{kind}: {detail}" if detail else kind)
        self.kind = kind


def encode_frame(seq: int, messages: Sequence[tuple[int, bytes]], lengths: Mapping[int, int]) -> bytes:
    """The wire bytes (delimiter included) of one frame; ValueError if it cannot be framed."""
    if not messages:
        raise ValueError("a frame carries at least one message")
    raw = bytearray([seq & 0xFF])
    for code, payload in messages:
        if lengths.get(code) != len(payload):
            raise ValueError(f"message code {code:#x}: payload of {len(payload)} bytes, "
                             f"expected {lengths.get(code)}")
        raw.append(code)
        raw += payload
    raw += crc16(bytes(raw)).to_bytes(2, "little")
    if len(raw) > MAX_RAW:
        raise ValueError(f"frame of {len(raw)} bytes exceeds {MAX_RAW}")
    return cobs.encode(bytes(raw)) + b"\x00"


def decode_frame(wire: bytes, lengths: Mapping[int, int]) -> Frame:
    """Decode one frame's wire bytes (without the delimiter); FrameError says why it is bad."""
    if len(wire) > MAX_WIRE:
        raise FrameError("oversize", f"{len(wire)} bytes")
    try:
        raw = cobs.decode(wire)
    except cobs.DecodeError as e:
        raise FrameError("cobs", str(e)) from None
    if len(raw) < MIN_RAW:
        raise FrameError("short", f"{len(raw)} bytes")
    body, crc = raw[:-2], int.from_bytes(raw[-2:], "little")
    if crc16(body) != crc:
        raise FrameError("crc", f"got {crc:#06x}, computed {crc16(body):#06x}")
    messages = []
    i = 1
    while i < len(body):
        code = body[i]
        n = lengths.get(code)
        if n is None:
            raise FrameError("unknown_code", f"{code:#x} at byte {i}")
        if i + 1 + n > len(body):
            raise FrameError("bad_length", f"code {code:#x} needs {n} bytes, {len(body) - i - 1} left")
        messages.append((code, bytes(body[i + 1:i + 1 + n])))
        i += 1 + n
    return Frame(seq=body[0], messages=tuple(messages))


class Deframer:
    """Splits a byte stream into frames; bad frames are counted in ``errors`` and dropped.

    Start unsynced (``synced=False``) when opening a link mid-stream: the bytes up to the first
    delimiter are discarded (counted in ``discarded_bytes``, not as an error). An over-long run
    without a delimiter is one ``oversize`` error, and the deframer resynchronises on the next one.
    ``lost_frames`` counts gaps in the sender's sequence numbers.
    """

    def __init__(self, lengths: Mapping[int, int], *, synced: bool = True,
                 on_error: Callable[[str], None] | None = None) -> None:
        self.lengths = dict(lengths)
        self.errors: collections.Counter[str] = collections.Counter()
        self.frames = 0
        self.discarded_bytes = 0
        self.lost_frames = 0
        self._buf = bytearray()
        self._synced = synced
        self._skipping = False  # inside an oversize run
        self._next_seq: int | None = None
        self._on_error = on_error

    def resync(self) -> None:
        """Forget buffered bytes and sequence numbers (a new connection)."""
        self._buf.clear()
        self._synced = False
        self._skipping = False
        self._next_seq = None

    def _error(self, kind: str) -> None:
        self.errors[kind] += 1
        if self._on_error is not None:
            self._on_error(kind)

    def feed(self, data: bytes) -> list[Frame]:
        """The frames completed by ``data``, oldest first."""
        out: list[Frame] = []
        buf = self._buf
        buf += data
        start = 0
        while True:
            end = buf.find(0, start)
            if end < 0:
                break
            chunk = bytes(buf[start:end])
            start = end + 1
            if not self._synced:
                self.discarded_bytes += len(chunk)
                self._synced = True
                continue
            if self._skipping:
                self._skipping = False
                continue
            if not chunk:
                continue
            try:
                frame = decode_frame(chunk, self.lengths)
            except FrameError as e:
                self._error(e.kind)
                continue
            if self._next_seq is not None and frame.seq != self._next_seq:
                self.lost_frames += (frame.seq - self._next_seq) & 0xFF
            self._next_seq = (frame.seq + 1) & 0xFF
            self.frames += 1
            out.append(frame)
        del buf[:start]
        if len(buf) > MAX_WIRE:
            if self._synced and not self._skipping:
                self._error("oversize")
            elif not self._synced:
                self.discarded_bytes += len(buf)
            self._skipping = self._synced
            buf.clear()
        return out
