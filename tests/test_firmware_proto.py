"""firmware_proto: the catalogue, the framing and the shared vectors (the C test reads the same)."""

import cantools
import pytest

from firmware_proto import vectors
from firmware_proto.__main__ import stream_outcomes
from firmware_proto.catalog import MAX_NODE_ID, catalog
from firmware_proto.framing import MAX_WIRE, Deframer, FrameError, crc16, decode_frame, encode_frame


def test_crc_is_ccitt_false_check_value():
    assert crc16(b"123456789") == 0x29B1
    assert crc16(b"") == 0xFFFF


def test_crc_vectors():
    rows = vectors.read("crc.txt")
    assert len(rows) >= 5
    for _, data, want in rows:
        assert crc16(b"" if data == "-" else bytes.fromhex(data)) == int(want, 16)


def test_message_vectors_round_trip_in_raw_units():
    cat = catalog()
    rows = vectors.read("messages.txt")
    assert {r[1] for r in rows} == set(cat.names())  # every message has vectors
    for _, name, code, hexpayload, *raw in rows:
        payload = bytes.fromhex(hexpayload)
        assert cat.code(name) == int(code)
        names = cat.signal_names(name)
        want = dict(zip(names, map(int, raw), strict=True))
        assert cat.decode(int(code), payload, scaling=False) == want
        assert cat.encode(name, want, scaling=False) == payload


def test_catalogue_fits_can_and_leaves_room_for_nodes():
    cat = catalog()
    ids = []
    for name in cat.names():
        m = cat.message(name)
        assert m.length <= 8, name
        for node in (0, MAX_NODE_ID):
            cid = cat.can_id(name, node)
            assert cid < 0x800 and cat.split_can_id(cid) == (cat.code(name), node)
            ids.append(cid)
    assert len(ids) == len(set(ids))
    # host commands win arbitration over telemetry; the e-stop over everything
    assert cat.can_id("ESTOP", 15) < cat.can_id("WHEEL_CMD", 0) < cat.can_id("STATUS", 0)
    with pytest.raises(ValueError):
        cat.can_id("STOP", 16)


def test_dbc_for_another_node_is_a_valid_dbc():
    db = cantools.database.load_string(catalog().dbc_for_node(5), database_format="dbc")
    assert db.get_message_by_name("WHEEL_CMD").frame_id == 0x035


def test_physical_scaling_and_strict_ranges():
    cat = catalog()
    p = cat.encode("WHEEL_CMD", {"seq": 1, "fl_radps": 6.2832, "fr_radps": -6.2832, "rl_radps": 0.0, "rr_radps": 40.955})
    d = cat.decode(cat.code("WHEEL_CMD"), p)
    assert d["fl_radps"] == pytest.approx(6.285) and d["fr_radps"] == pytest.approx(-6.285)
    with pytest.raises(ValueError, match="fl_radps"):
        cat.encode("WHEEL_CMD", {"seq": 1, "fl_radps": 41.0, "fr_radps": 0, "rl_radps": 0, "rr_radps": 0})
    with pytest.raises(ValueError, match="payload of 3 bytes"):
        cat.decode(cat.code("WHEEL_CMD"), b"\x00\x00\x00")


def _frames():
    return [r for r in vectors.read("frames.txt")]


def test_good_frame_vectors_encode_and_decode():
    lengths = catalog().lengths
    good = [r for r in _frames() if r[0] == "F"]
    assert len(good) >= 5
    for _, seq, wire, n, *msgs in good:
        expect = [(int(c), bytes.fromhex(p)) for c, p in (m.split(":") for m in msgs)]
        assert len(expect) == int(n)
        assert encode_frame(int(seq), expect, lengths).hex() == wire
        frame = decode_frame(bytes.fromhex(wire)[:-1], lengths)
        assert frame.seq == int(seq) and list(frame.messages) == expect


def test_bad_frame_vectors_are_rejected_with_the_stated_reason():
    lengths = catalog().lengths
    bad = [r for r in _frames() if r[0] == "B"]
    assert {r[1] for r in bad} == {"crc", "cobs", "short", "unknown_code", "bad_length", "oversize"}
    for _, kind, wire in bad:
        with pytest.raises(FrameError) as ei:
            decode_frame(bytes.fromhex(wire)[:-1], lengths)
        assert ei.value.kind == kind
        d = Deframer(lengths)
        assert d.feed(bytes.fromhex(wire)) == [] and d.errors[kind] == 1


def test_stream_vectors_resynchronise():
    lengths = catalog().lengths
    for _, data, expect in (r for r in _frames() if r[0] == "S"):
        raw = bytes.fromhex(data)
        assert stream_outcomes(raw) == expect.split(",")
        # fed in one piece the same frames come out, and the same errors are counted
        d = Deframer(lengths)
        seqs = [str(f.seq) for f in d.feed(raw)]
        assert seqs == [o for o in expect.split(",") if o.isdigit()]
        assert sum(d.errors.values()) == len(expect.split(",")) - len(seqs)


def test_every_single_bit_flip_of_a_wheel_frame_is_rejected():
    cat = catalog()
    good = [r for r in _frames() if r[0] == "F" and int(r[3]) == 5][0]
    wire = bytes.fromhex(good[2])
    original = decode_frame(wire[:-1], cat.lengths)
    rejected = 0
    for i in range(len(wire) - 1):
        for bit in range(8):
            w = bytearray(wire)
            w[i] ^= 1 << bit
            d = Deframer(cat.lengths)
            frames = d.feed(bytes(w))
            assert all(f == original for f in frames)  # never a different frame
            rejected += not frames
    assert rejected == (len(wire) - 1) * 8


def test_deframer_unsynced_start_oversize_and_lost_frames():
    cat = catalog()
    lengths = cat.lengths
    hb = [encode_frame(s, [(cat.code("HEARTBEAT"), bytes([s]))], lengths) for s in range(5)]
    d = Deframer(lengths, synced=False)
    out = d.feed(hb[0][3:] + hb[1])  # opened mid-frame: the fragment is discarded, not an error
    assert [f.seq for f in out] == [1] and sum(d.errors.values()) == 0 and d.discarded_bytes > 0
    out = d.feed(hb[3] + b"\x01" * (MAX_WIRE + 5))  # frame 2 lost; then a long run of garbage
    assert [f.seq for f in out] == [3] and d.lost_frames == 1 and d.errors["oversize"] == 1
    out = d.feed(b"\x01" * 10 + b"\x00" + hb[4])
    assert [f.seq for f in out] == [4] and d.errors["oversize"] == 1


def test_encode_frame_refuses_bad_input():
    cat = catalog()
    with pytest.raises(ValueError, match="expected 8"):
        encode_frame(0, [(cat.code("WHEEL_CMD"), b"\x00")], cat.lengths)
    with pytest.raises(ValueError, match="exceeds"):
        encode_frame(0, [(cat.code("WHEEL_CMD"), bytes(8))] * 7, cat.lengths)
    with pytest.raises(ValueError, match="at least one"):
        encode_frame(0, [], cat.lengths)


def test_vectors_are_up_to_date():
    generated = vectors.generate()
    for name, text in generated.items():
        assert (vectors.VECTOR_DIR / name).read_text() == text, f"regenerate {name}: python -m firmware_proto gen-vectors"
