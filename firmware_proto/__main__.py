"""``python -m firmware_proto``: debugging tools for the motor MCU protocol.

``decode FILE|-``        a captured serial byte stream → JSON lines (one per frame; bad frames as
                         ``{"error": ...}`` lines) and a summary with the bad-frame counts on stderr
``encode [FILE|-]``      JSON lines (as ``decode`` prints them) → the serial byte stream
``dbc --node N``         the DBC with the CAN IDs of node N (for candump / SavvyCAN)
``gen-vectors [--check]`` rewrite (or verify) firmware_proto/vectors/
``gen-c [--check]``      rewrite (or verify) the cantools-generated C in firmware_proto/c/
"""

from __future__ import annotations

import argparse
import collections
import json
import pathlib
import re
import subprocess
import sys
import tempfile

from firmware_proto.catalog import DBC_PATH, catalog
from firmware_proto.framing import FrameError, decode_frame, encode_frame

C_DIR = pathlib.Path(__file__).with_name("c")
C_NAME = "rn_msgs"
CANTOOLS_ARGS = ["generate_c_source", "--use-round", "--no-floating-point-numbers", "--database-name", C_NAME]


class CliError(Exception):
    pass


def _read_input(path: str) -> bytes:
    if path == "-":
        return sys.stdin.buffer.read()
    try:
        return pathlib.Path(path).read_bytes()
    except OSError as e:
        raise CliError(f"{path}: cannot read: {e.strerror or e}") from None


def decode_stream(data: bytes, raw: bool = False):
    """Yield one JSON-able dict per frame or bad frame, in stream order."""
    cat = catalog()
    offset = 0
    for chunk in data.split(b"\x00")[:-1]:
        start, offset = offset, offset + len(chunk) + 1
        if not chunk:
            continue
        try:
            frame = decode_frame(chunk, cat.lengths)
        except FrameError as e:
            yield {"error": e.kind, "offset": start, "detail": str(e), "bytes": chunk.hex()}
            continue
        msgs = []
        for code, payload in frame.messages:
            sig = cat.decode(code, payload, scaling=not raw)
            msgs.append({"name": cat.name(code), "signals": sig})
        yield {"seq": frame.seq, "offset": start, "messages": msgs}
    tail = data[offset:]
    if tail:
        yield {"error": "incomplete", "offset": offset, "detail": "no delimiter at the end", "bytes": tail.hex()}


def cmd_decode(args) -> int:
    data = _read_input(args.file)
    counts: collections.Counter[str] = collections.Counter()
    out = sys.stdout
    for rec in decode_stream(data, raw=args.raw):
        counts["error" if "error" in rec else "frames"] += 1
        if "error" in rec:
            counts[rec["error"]] += 1
        out.write(json.dumps(rec) + "\n")
    bad = {k: v for k, v in counts.items() if k not in ("frames", "error")}
    detail = ", ".join(f"{k}: {v}" for k, v in sorted(bad.items()))
    print(f"{counts['frames']} good frames, {counts['error']} bad" + (f" ({detail})" if detail else ""),
          file=sys.stderr)
    return 0


def encode_records(lines, source: str, raw: bool = False) -> bytes:
    """The byte stream of JSON-lines records ``{"seq": n, "messages": [{"name", "signals"}]}``
    (``seq`` optional; a record may also be one message ``{"name", "signals"}``)."""
    cat = catalog()
    out = bytearray()
    seq = 0
    for lineno, line in enumerate(lines, 1):
        if not line.strip():
            continue
        where = f"{source}:{lineno}"
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as e:
            raise CliError(f"{where}: expected a JSON object, got invalid JSON ({e.msg})") from None
        if not isinstance(rec, dict):
            raise CliError(f"{where}: expected a JSON object")
        if "error" in rec:
            continue  # decode's bad-frame lines
        msgs = rec["messages"] if "messages" in rec else [rec]
        if not isinstance(msgs, list) or not msgs:
            raise CliError(f"{where}: messages: expected a non-empty list")
        seq = int(rec.get("seq", seq)) & 0xFF
        encoded = []
        for m in msgs:
            if not isinstance(m, dict) or "name" not in m:
                raise CliError(f"{where}: expected a message with a name")
            try:
                code = cat.code(str(m["name"]))
                encoded.append((code, cat.encode(code, m.get("signals", {}), scaling=not raw)))
            except (KeyError, ValueError) as e:
                raise CliError(f"{where}: {e.args[0] if e.args else e}") from None
        try:
            out += encode_frame(seq, encoded, cat.lengths)
        except ValueError as e:
            raise CliError(f"{where}: {e}") from None
        seq = (seq + 1) & 0xFF
    return bytes(out)


def cmd_encode(args) -> int:
    if args.file == "-":
        text, source = sys.stdin.read(), "<stdin>"
    else:
        text, source = _read_input(args.file).decode("utf-8", "replace"), args.file
    data = encode_records(text.splitlines(), source, raw=args.raw)
    if args.output:
        pathlib.Path(args.output).write_bytes(data)
    else:
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
    return 0


def cmd_dbc(args) -> int:
    sys.stdout.write(catalog().dbc_for_node(args.node))
    return 0


def cmd_gen_vectors(args) -> int:
    from firmware_proto import vectors

    _self_check_vectors()
    return _write_or_check(vectors.VECTOR_DIR, vectors.generate(), args.check, ignore=None)


def _self_check_vectors() -> None:
    """The stream vectors state their outcomes by hand; the Python deframer must agree."""
    from firmware_proto import vectors

    for line in vectors.frame_lines():
        if line.startswith("S "):
            _, data, expect = line.split()
            got = stream_outcomes(bytes.fromhex(data))
            if got != expect.split(","):
                raise CliError(f"stream vector outcomes {expect} disagree with the deframer ({got})")


def stream_outcomes(data: bytes) -> list[str]:
    """Feed ``data`` byte by byte to a fresh deframer: frame seqs and error names, in order."""
    from firmware_proto.framing import Deframer

    got: list[str] = []
    d = Deframer(catalog().lengths, on_error=got.append)
    for b in data:
        got.extend(str(f.seq) for f in d.feed(bytes([b])))
    return got


def generate_c() -> dict[str, str]:
    """cantools' C for the DBC, plus the test glue that checks it against the message vectors."""
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "cantools", *CANTOOLS_ARGS, "-o", tmp, str(DBC_PATH)],
                       check=True, capture_output=True)
        files = {p.name: _guard_float(p.read_text()) for p in sorted(pathlib.Path(tmp).iterdir())}
    files.update(_glue())
    return files


_PHYS_DEF = re.compile(r"^bool \w+_is_in_phys_range\(double value\)\n\{\n.*?^\}\n", re.M | re.S)
_PHYS_DECL = re.compile(r"^bool \w+_is_in_phys_range\(double value\);\n", re.M)


def _guard_float(text: str) -> str:
    """cantools emits ``*_is_in_phys_range(double)`` helpers even with --no-floating-point-numbers;
    put them (and math.h) under ``#ifndef RN_MSGS_NO_FLOAT`` so an FPU-less build has no float."""
    def wrap(m: re.Match) -> str:
        return f"#ifndef RN_MSGS_NO_FLOAT\n{m.group(0)}#endif\n"

    text = text.replace("#include <math.h>\n", "#ifndef RN_MSGS_NO_FLOAT\n#include <math.h>\n#endif\n")
    return _PHYS_DECL.sub(wrap, _PHYS_DEF.sub(wrap, text))


def _c_type(sig) -> str:
    bits = next(b for b in (8, 16, 32, 64) if sig.length <= b)
    return f"{'int' if sig.is_signed else 'uint'}{bits}_t"


def _glue() -> dict[str, str]:
    head = "/* Generated by `python -m firmware_proto gen-c` from robotnav.dbc: test glue. */\n"
    h = (head + "#ifndef RN_MSGS_GLUE_H\n#define RN_MSGS_GLUE_H\n#include <stddef.h>\n#include <stdint.h>\n"
         "/* Unpack ``payload`` and compare with ``raw`` (DBC signal order), then pack ``raw`` and compare\n"
         "   with ``payload``. 0 if both agree; negative otherwise. */\n"
         "int rn_glue_check(const char *name, const uint8_t *payload, size_t len, const long long *raw, int n);\n"
         "#endif\n")
    c = [head, "#include <string.h>\n", '#include "rn_msgs.h"\n', '#include "rn_msgs_glue.h"\n\n',
         "int rn_glue_check(const char *name, const uint8_t *payload, size_t len, const long long *raw, int n)\n{\n"]
    for m in catalog().db.messages:
        low = m.name.lower()
        t = f"struct {C_NAME}_{low}_t"
        c.append(f'    if (strcmp(name, "{m.name}") == 0) {{\n        {t} m;\n        uint8_t buf[{m.length}];\n')
        c.append(f"        if (n != {len(m.signals)} || len != {m.length}u) return -1;\n")
        c.append(f"        if ({C_NAME}_{low}_unpack(&m, payload, len) != 0) return -2;\n")
        for i, sig in enumerate(m.signals):
            c.append(f"        if ((long long)m.{sig.name.lower()} != raw[{i}]) return -3;\n")
        c.append("        memset(&m, 0, sizeof m);\n")
        for i, sig in enumerate(m.signals):
            c.append(f"        m.{sig.name.lower()} = ({_c_type(sig)})raw[{i}];\n")
        c.append(f"        if ({C_NAME}_{low}_pack(buf, &m, sizeof buf) != (int)len) return -4;\n")
        c.append("        return memcmp(buf, payload, len) == 0 ? 0 : -5;\n    }\n")
    c.append("    return -100; /* unknown message name */\n}\n")
    return {"test/rn_msgs_glue.h": h, "test/rn_msgs_glue.c": "".join(c)}


_STAMP = re.compile(r"generated by cantools version \S+ .*")


def cmd_gen_c(args) -> int:
    return _write_or_check(C_DIR, generate_c(), args.check, ignore=_STAMP)


def _write_or_check(folder: pathlib.Path, files: dict[str, str], check: bool, ignore) -> int:
    def norm(text: str) -> str:
        return ignore.sub("generated by cantools", text) if ignore is not None else text

    stale = [name for name, text in files.items()
             if not (folder / name).exists() or norm((folder / name).read_text()) != norm(text)]
    if check:
        for name in stale:
            print(f"{folder / name}: out of date (regenerate with python -m firmware_proto)", file=sys.stderr)
        return 1 if stale else 0
    for name in stale:
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(files[name])
        print(f"wrote {folder / name}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m firmware_proto", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("decode", help="serial byte stream -> JSON lines")
    d.add_argument("file", help="capture file, or - for stdin")
    d.add_argument("--raw", action="store_true", help="raw integers instead of SI values")
    d.set_defaults(fn=cmd_decode)
    e = sub.add_parser("encode", help="JSON lines -> serial byte stream")
    e.add_argument("file", nargs="?", default="-", help="JSON lines file, or - for stdin (default)")
    e.add_argument("-o", "--output", help="write here instead of stdout")
    e.add_argument("--raw", action="store_true", help="signals are raw integers")
    e.set_defaults(fn=cmd_encode)
    b = sub.add_parser("dbc", help="the DBC for one CAN node id")
    b.add_argument("--node", type=int, default=0, choices=range(16), metavar="0..15")
    b.set_defaults(fn=cmd_dbc)
    for name, fn in (("gen-vectors", cmd_gen_vectors), ("gen-c", cmd_gen_c)):
        g = sub.add_parser(name, help=f"regenerate ({'vectors' if 'vec' in name else 'C code'})")
        g.add_argument("--check", action="store_true", help="only verify; exit 1 if out of date")
        g.set_defaults(fn=fn)
    args = p.parse_args(argv)
    try:
        return args.fn(args)
    except CliError as e:
        print(f"firmware_proto: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
