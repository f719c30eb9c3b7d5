"""Shared test vectors (``firmware_proto/vectors/*.txt``), read by the Python tests and the C test.

Plain text so that a C99 harness reads them with ``fgets``/``strtol``; one vector a line, ``#``
starts a comment. Hex strings are lowercase without separators.

``crc.txt``       ``C <data hex> <crc16 hex>``
``messages.txt``  ``M <name> <code> <payload hex> <raw value>...`` (raw integers in DBC signal order)
``frames.txt``    ``F <seq> <wire hex incl. the 0x00> <n> <code>:<payload hex>...``  a good frame
                  ``B <error> <wire hex incl. the 0x00>``                           a bad frame
                  ``S <stream hex> <outcome>,...`` a byte stream fed to a fresh (synced) deframer;
                  outcomes in order: a frame's seq number, or an error name

``python -m firmware_proto gen-vectors`` rewrites them from this module (``--check`` compares).
"""

from __future__ import annotations

import math
import pathlib
import random

from cobs import cobs

from firmware_proto.catalog import catalog
from firmware_proto.framing import crc16, encode_frame

VECTOR_DIR = pathlib.Path(__file__).with_name("vectors")


def _raw_range(sig) -> tuple[int, int]:
    """The raw values the field can hold that are inside the DBC's [min|max]."""
    n = sig.length
    lo, hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig.is_signed else (0, (1 << n) - 1)
    if sig.minimum is not None:
        lo = max(lo, math.ceil((sig.minimum - sig.offset) / sig.scale - 1e-9))
    if sig.maximum is not None:
        hi = min(hi, math.floor((sig.maximum - sig.offset) / sig.scale + 1e-9))
    return lo, hi


def crc_lines() -> list[str]:
    rng = random.Random(1)
    data = [b"123456789", b"", b"\x00", b"\xff" * 8, bytes(range(64))]
    data += [bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 40))) for _ in range(5)]
    return [f"C {d.hex() or '-'} {crc16(d):04x}" for d in data]


def message_lines() -> list[str]:
    cat = catalog()
    rng = random.Random(2)
    out = []
    for m in cat.db.messages:
        ranges = [_raw_range(s) for s in m.signals]
        cases = [[0] * len(ranges), [lo for lo, _ in ranges], [hi for _, hi in ranges]]
        cases += [[rng.randint(lo, hi) for lo, hi in ranges] for _ in range(3)]
        for raw in dict.fromkeys(map(tuple, cases)):  # distinct cases, in order
            payload = cat.encode(m.name, dict(zip([s.name for s in m.signals], raw, strict=True)), scaling=False)
            out.append(f"M {m.name} {m.frame_id >> 4} {payload.hex()} " + " ".join(map(str, raw)))
    return out


def _wheel_group(cat, sample: int, counts, speeds_raw, t_us: int) -> list[tuple[int, bytes]]:
    group = []
    for name, c, v in zip(("WHEEL_FL", "WHEEL_FR", "WHEEL_RL", "WHEEL_RR"), counts, speeds_raw, strict=True):
        group.append((cat.code(name), cat.encode(name, {"sample": sample, "count": c, "speed_radps": v},
                                                 scaling=False)))
    group.append((cat.code("WHEEL_TIME"), cat.encode("WHEEL_TIME", {"sample": sample, "mcu_time_us": t_us},
                                                     scaling=False)))
    return group


def _good_frames() -> list[tuple[int, list[tuple[int, bytes]]]]:
    cat = catalog()
    enc = cat.encode
    return [
        (0, [(cat.code("HEARTBEAT"), enc("HEARTBEAT", {"counter": 0}))]),
        (255, [(cat.code("STOP"), enc("STOP", {"seq": 7}))]),
        (1, [(cat.code("WHEEL_CMD"), enc("WHEEL_CMD", {"seq": 1, "fl_radps": 1257, "fr_radps": -1257,
                                                       "rl_radps": 0, "rr_radps": -8192}, scaling=False))]),
        (2, [(cat.code("HELLO"), enc("HELLO", {"protocol_version": cat.protocol_version}))]),
        (3, [(cat.code("PARAM_SET"), enc("PARAM_SET", {"param_id": 4, "token": 9, "value": 200}))]),
        (4, [(cat.code("STATUS"), enc("STATUS", {"fault_watchdog": 1, "fault_overcurrent": 0,
                                                 "fault_undervoltage": 0, "fault_estop": 1, "fault_driver": 0,
                                                 "fault_encoder": 0, "mode": 3, "battery_v": 11950,
                                                 "last_cmd_seq": 200, "rx_errors": 3, "watchdog_trips": 1},
                                         scaling=False))]),
        (5, _wheel_group(cat, 17, [0, -1, 123456, -2147483648], [3142, -3142, 0, 1], 10_000_000)),
        (6, _wheel_group(cat, 0, [0, 0, 0, 0], [0, 0, 0, 0], 0)),  # all zeros: COBS at work
        (7, [(cat.code("ESTOP"), enc("ESTOP", {"reason": 1})),
             (cat.code("CLEAR_FAULT"), enc("CLEAR_FAULT", {"clear_watchdog": 1, "clear_overcurrent": 0,
                                                           "clear_undervoltage": 0, "clear_estop": 1,
                                                           "clear_driver": 0, "clear_encoder": 0}))]),
    ]


def _wire(seq, msgs) -> bytes:
    return encode_frame(seq, msgs, catalog().lengths)


def _raw_to_wire(raw: bytes) -> bytes:
    return cobs.encode(raw) + b"\x00"


def _with_crc(body: bytes) -> bytes:
    return body + crc16(body).to_bytes(2, "little")


def frame_lines() -> list[str]:
    cat = catalog()
    out = ["# good frames"]
    good = _good_frames()
    for seq, msgs in good:
        w = _wire(seq, msgs)
        out.append(f"F {seq} {w.hex()} {len(msgs)} " + " ".join(f"{c}:{p.hex()}" for c, p in msgs))
    out.append("# bad frames")
    hb = _wire(*good[0])
    cmd_raw = cobs.decode(_wire(*good[2])[:-1])
    flipped = bytearray(cmd_raw)
    flipped[3] ^= 0x10
    bad = [
        ("crc", _raw_to_wire(bytes(flipped))),  # a flipped payload bit
        ("crc", _raw_to_wire(cmd_raw[:-1] + bytes([cmd_raw[-1] ^ 1]))),  # a flipped CRC bit
        ("cobs", bytes([0x09]) + hb[1:]),  # a code byte pointing past the end
        ("cobs", bytes([0x05, 0x01]) + b"\x00"),
        ("short", _raw_to_wire(b"\x01\x40")),
        ("short", _raw_to_wire(_with_crc(b"\x01"))),  # a valid CRC but no message
        ("unknown_code", _raw_to_wire(_with_crc(b"\x01\x7e\x00"))),
        ("bad_length", _raw_to_wire(_with_crc(bytes([1, cat.code("WHEEL_CMD"), 1, 2, 3])))),  # truncated
        ("bad_length", _raw_to_wire(_with_crc(bytes([1, cat.code("HEARTBEAT"), 5, cat.code("HEARTBEAT")])))),
        ("oversize", _raw_to_wire(_with_crc(bytes([1]) + bytes([cat.code("HEARTBEAT"), 1]) * 40))),
    ]
    for kind, w in bad:
        out.append(f"B {kind} {w.hex()}")
    out.append("# streams: resynchronisation after garbage, truncation and flipped bits")
    f0, f1, f2 = (_wire(*good[i]) for i in (0, 6, 3))
    streams = [
        (f0 + f1 + f2, ["0", "5", "2"]),
        (b"\x13\x37\x42" + b"\x00" + f0, ["cobs", "0"]),  # garbage before a delimiter: one bad frame
        (f1[: len(f1) // 2] + f0 + f2, ["crc", "2"]),  # a truncated frame swallows the next one
        (f1[:5] + bytes([f1[5] ^ 0x04]) + f1[6:] + f2, ["cobs", "2"]),  # a flipped bit in a COBS code
        (b"\x00\x00" + f0 + b"\x00" + f2, ["0", "2"]),  # empty frames are ignored
        (b"\x01" * 100 + b"\x00" + f0, ["oversize", "0"]),  # no delimiter for too long
    ]
    for data, outcomes in streams:
        out.append(f"S {data.hex()} {','.join(outcomes)}")
    return out


def generate() -> dict[str, str]:
    head = "# generated by `python -m firmware_proto gen-vectors`; see firmware_proto/vectors.py\n"
    return {"crc.txt": head + "\n".join(crc_lines()) + "\n",
            "messages.txt": head + "\n".join(message_lines()) + "\n",
            "frames.txt": head + "\n".join(frame_lines()) + "\n"}


def read(name: str) -> list[list[str]]:
    """The vectors of one file as lists of fields (comments and blank lines dropped)."""
    lines = (VECTOR_DIR / name).read_text().splitlines()
    return [ln.split() for ln in lines if ln.strip() and not ln.startswith("#")]
