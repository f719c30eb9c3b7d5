"""Typed, validated loading of YAML into frozen dataclasses.

A section is a frozen dataclass whose fields are declared with :func:`param` (bounds, choices).
Loading checks, for every key: unknown keys (typos are never ignored), missing required keys,
wrong types and out-of-range values, and raises :class:`ConfigError` with one line naming the
file, the dotted key, what was expected and what was found. A section may add cross-field checks
in a ``check()`` method that raises :class:`Invalid`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import pathlib
import stat
import types
import typing
from typing import Any, BinaryIO, Iterator, Literal, Mapping

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import Resolver
from yaml.scanner import Scanner

from robotnav.core.errors import ConfigError

_CParser: Any
try:
    from yaml._yaml import CParser as _CParser
except ImportError:  # PyYAML built without libyaml: the pure-Python parser, with the same limits
    _CParser = None

MISSING = dataclasses.MISSING


class Invalid(Exception):
    """Raised from a section's ``check()``: ``key`` is relative to the section."""

    def __init__(self, key: str, expected: str, got: Any = None) -> None:
        super().__init__(key, expected, got)
        self.key, self.expected, self.got = key, expected, got


def param(default: Any = MISSING, *, gt: float | None = None, ge: float | None = None,
          lt: float | None = None, le: float | None = None, doc: str = "",
          max_items: int | None = None, default_factory: Any = MISSING) -> Any:
    """A dataclass field with numeric bounds (applied to each element of a tuple) and, for a
    list, the most items it may hold (checked before its items are converted)."""
    meta = {"gt": gt, "ge": ge, "lt": lt, "le": le, "doc": doc, "max_items": max_items}
    if default_factory is not MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


class Context:
    """Where values come from: the file name (for messages) and its folder (for relative paths)."""

    def __init__(self, source: str | pathlib.Path) -> None:
        self.source = str(source)
        self.base_dir = pathlib.Path(source).resolve().parent if source else pathlib.Path.cwd()


def _show(v: Any) -> str:
    if isinstance(v, str):
        return repr(v) if len(v) <= 60 else repr(v[:60]) + f"... ({len(v)} characters)"
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 10**15:
        if v.bit_length() > 1000:  # past float, and maybe past int-to-text conversion
            return f"a whole number of about {int(v.bit_length() * 0.30103)} digits"
        return f"{v:.3g}"
    if isinstance(v, Mapping):
        return "a mapping"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if v is None:
        return "nothing"
    return str(v)


def _num_text(v: float) -> str:
    if float(v).is_integer() and abs(v) < 1e12:
        return str(int(v))
    return f"{v:g}"


def _bounds_text(meta: Mapping[str, Any]) -> str:
    parts = []
    for k, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(k) is not None:
            parts.append(f"{sym} {_num_text(meta[k])}")
    return " and ".join(parts)


def _check_bounds(value: float, meta: Mapping[str, Any], what: str, ctx: Context, key: str) -> None:
    gt, ge, lt, le = (meta.get(k) for k in ("gt", "ge", "lt", "le"))
    ok = ((gt is None or value > gt) and (ge is None or value >= ge)
          and (lt is None or value < lt) and (le is None or value <= le))
    if not ok:
        raise ConfigError(ctx.source, key, f"{what} {_bounds_text(meta)}", _show(value))


def convert(tp: Any, value: Any, ctx: Context, key: str, meta: Mapping[str, Any] | None = None) -> Any:
    """Convert one YAML value to type ``tp``, or raise ConfigError."""
    meta = meta or {}
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)

    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:
            return convert(non_none[0], value, ctx, key, meta)
        raise TypeError(f"unsupported union {tp}")
    if origin is Literal:
        if value not in args:
            raise ConfigError(ctx.source, key, "one of " + ", ".join(map(str, args)), _show(value))
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(ctx.source, key, "true or false", _show(value))
        return value
    if tp is float:
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or (isinstance(value, int) and value.bit_length() > 1000) or not math.isfinite(value)):
            raise ConfigError(ctx.source, key, "a number" + (f" {_bounds_text(meta)}" if _bounds_text(meta) else ""), _show(value))
        _check_bounds(float(value), meta, "a number", ctx, key)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(ctx.source, key, "a whole number" + (f" {_bounds_text(meta)}" if _bounds_text(meta) else ""), _show(value))
        _check_bounds(value, meta, "a whole number", ctx, key)
        return value
    if tp is str:
        if not isinstance(value, str) or not value:
            raise ConfigError(ctx.source, key, "a non-empty string", _show(value))
        return value
    if tp is pathlib.Path:
        if not isinstance(value, str) or not value:
            raise ConfigError(ctx.source, key, "a file path", _show(value))
        p = pathlib.Path(value).expanduser()
        return p if p.is_absolute() else (ctx.base_dir / p)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(ctx.source, key, f"a list ({_tuple_desc(args)})", _show(value))
        most = meta.get("max_items")
        if most is not None:
            if len(value) > most:
                raise ConfigError(ctx.source, key, f"a list of at most {most} items", _show(list(value)))
            meta = {**meta, "max_items": None}
        if len(args) == 2 and args[1] is Ellipsis:
            elem_types = [args[0]] * len(value)
        else:
            elem_types = list(args)
            if len(value) != len(args):
                raise ConfigError(ctx.source, key, f"a list of {len(args)} ({_tuple_desc(args)})",
                                  _show(list(value)))
        return tuple(convert(t, v, ctx, f"{key}[{i}]", meta) for i, (t, v) in enumerate(zip(elem_types, value, strict=True)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(ctx.source, key, "a mapping", _show(value))
        return {str(k): convert(args[1], v, ctx, f"{key}.{k}") for k, v in value.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return load_section(tp, value, ctx, key)
    raise TypeError(f"unsupported config type {tp!r} at {key}")


def _tuple_desc(args: tuple) -> str:
    name = {float: "numbers", int: "whole numbers", str: "strings"}
    if len(args) == 2 and args[1] is Ellipsis:
        return name.get(args[0], "items")
    return name.get(args[0], "items") if args else "items"


def load_section(cls: type, data: Any, ctx: Context, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from mapping ``data``, validating every key."""
    custom = getattr(cls, "from_config", None)
    if custom is not None:
        return custom(data, ctx, prefix)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(ctx.source, prefix or "(top level)", "a mapping", _show(data))
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for k in data:
        if k not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(ctx.source, _join(prefix, str(k)), f"a known key ({known})", "an unknown key")
    kwargs = {}
    for name, f in fields.items():
        key = _join(prefix, name)
        if name in data:
            kwargs[name] = convert(hints[name], data[name], ctx, key, f.metadata)
        elif f.default is MISSING and f.default_factory is MISSING:
            if dataclasses.is_dataclass(hints[name]) and _all_defaulted(hints[name]):
                kwargs[name] = load_section(hints[name], {}, ctx, key)
            else:
                raise ConfigError(ctx.source, key, f"a value ({_describe(hints[name], f.metadata)})", "nothing (missing key)")
    try:
        obj = cls(**kwargs)
    except Invalid as e:  # raised by __post_init__
        raise ConfigError(ctx.source, _join(prefix, e.key), e.expected, None if e.got is None else _show(e.got)) from None
    check = getattr(obj, "check", None)
    if check is not None:
        try:
            check()
        except Invalid as e:
            raise ConfigError(ctx.source, _join(prefix, e.key), e.expected, None if e.got is None else _show(e.got)) from None
    return obj


def _all_defaulted(cls: type) -> bool:
    return all(f.default is not MISSING or f.default_factory is not MISSING
               for f in dataclasses.fields(cls) if f.init)


def _describe(tp: Any, meta: Mapping[str, Any]) -> str:
    b = _bounds_text(meta)
    if tp is float:
        return "a number" + (f" {b}" if b else "")
    if tp is int:
        return "a whole number" + (f" {b}" if b else "")
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return str(getattr(tp, "__name__", tp))


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


# Limits of the YAML files a user can hand us (configs, scenarios, missions, calibrations, maps).
# The largest bundled file is under 4 KiB; these leave room for hand-written files with hundreds
# of waypoints or obstacles while keeping a hostile file's parse under a second or so.
MAX_YAML_BYTES = 256 << 10  # 256 KiB
MAX_YAML_DEPTH = 32  # nesting of mappings and lists (the deepest bundled file has 4)
MAX_YAML_NODES = 50_000  # scalars + collections, counting each alias at the size it expands to


class FileRefused(Exception):
    """A path that is not a regular file under the size limit: ``expected`` and ``got`` texts."""

    def __init__(self, expected: str, got: str) -> None:
        super().__init__(f"expected {expected}, got {got}")
        self.expected, self.got = expected, got


def _size_text(n: int) -> str:
    for unit, k in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= k:
            return f"{n / k:.3g} {unit}"
    return f"{n} bytes"


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


@contextlib.contextmanager
def open_limited(path: str | pathlib.Path, max_bytes: int, what: str = "file") -> Iterator[tuple[BinaryIO, int]]:
    """Open a regular file of at most ``max_bytes``: yields the binary file and its size.

    ``os.stat`` refuses devices, FIFOs, sockets and directories before anything is opened (a FIFO
    would block, ``/dev/zero`` never ends), and files over the limit before a byte is read. The
    file is then opened non-blocking and checked again on the open descriptor (the path may have
    been swapped in between). Raises :class:`FileRefused`, or ``OSError``/``ValueError`` as
    ``os.stat`` does (no such file, permission, a NUL in the name).
    """
    expected = f"a regular {what} of at most {_size_text(max_bytes)}"
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise FileRefused(expected, _kind(st.st_mode))
    if st.st_size > max_bytes:
        raise FileRefused(expected, _size_text(st.st_size))
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FileRefused(expected, _kind(st.st_mode))
        if st.st_size > max_bytes:
            raise FileRefused(expected, _size_text(st.st_size))
        yield f, st.st_size


def read_limited(path: str | pathlib.Path, max_bytes: int, what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (see :func:`open_limited`); a file
    that grows past the limit while it is read is refused too."""
    with open_limited(path, max_bytes, what) as (f, _):
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise FileRefused(f"a regular {what} of at most {_size_text(max_bytes)}",
                          f"more than {_size_text(max_bytes)}")
    return data


class YamlLimit(yaml.YAMLError):
    """A document beyond the loader's limits (depth, size, aliases, duplicate keys)."""

    def __init__(self, problem: str, mark: Any = None) -> None:
        super().__init__(problem)
        self.problem, self.problem_mark = problem, mark


class _BoundedComposer:
    """PyYAML's composer that refuses, while composing (before any object is built): nesting
    deeper than ``MAX_YAML_DEPTH``, a document of more than ``MAX_YAML_NODES`` nodes (an alias
    counts as the subtree it stands for, so an alias bomb is caught), a recursive alias, and a
    duplicate key in a mapping. One document per stream is PyYAML's own rule for ``load``."""

    anchors: dict[str, Any]
    get_single_node = Composer.get_single_node
    compose_document = Composer.compose_document
    compose_scalar_node = Composer.compose_scalar_node
    compose_sequence_node = Composer.compose_sequence_node
    compose_mapping_node = Composer.compose_mapping_node

    def _init_limits(self) -> None:
        self.anchors = {}
        self._depth = 0
        self._sizes: dict[int, int] = {}  # id(node) -> expanded size, once the node is complete

    def compose_node(self, parent: Any, index: Any) -> Any:
        me: Any = self
        if me.check_event(yaml.AliasEvent):
            event = me.peek_event()
            node = Composer.compose_node(me, parent, index)
            if id(node) not in self._sizes:
                raise YamlLimit(f"a recursive alias *{event.anchor}", event.start_mark)
            return node
        self._depth += 1
        if self._depth > MAX_YAML_DEPTH:
            raise YamlLimit(f"nesting deeper than {MAX_YAML_DEPTH} levels", me.peek_event().start_mark)
        try:
            node = Composer.compose_node(me, parent, index)
        finally:
            self._depth -= 1
        sizes = self._sizes
        if isinstance(node, yaml.MappingNode):
            size = 1 + sum(sizes[id(k)] + sizes[id(v)] for k, v in node.value)
            seen: set[tuple[str, str]] = set()
            for k, _ in node.value:
                if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                    if (k.tag, k.value) in seen:
                        raise YamlLimit(f"a duplicate key {k.value!r:.40}", k.start_mark)
                    seen.add((k.tag, k.value))
        elif isinstance(node, yaml.SequenceNode):
            size = 1 + sum(sizes[id(v)] for v in node.value)
        else:
            size = 1
        if size > MAX_YAML_NODES:
            raise YamlLimit(f"more than {MAX_YAML_NODES} nodes (aliases counted as expanded)",
                            getattr(node, "start_mark", None))
        sizes[id(node)] = size
        return node


class BoundedSafeLoader(_BoundedComposer, Reader, Scanner, Parser, SafeConstructor, Resolver):
    """The pure-Python safe loader with the limits of :class:`_BoundedComposer`."""

    def __init__(self, stream: Any) -> None:
        Reader.__init__(self, stream)
        Scanner.__init__(self)
        Parser.__init__(self)
        SafeConstructor.__init__(self)
        Resolver.__init__(self)
        self._init_limits()


if _CParser is not None:
    class _FastBoundedLoader(_BoundedComposer, _CParser, SafeConstructor, Resolver):
        """libyaml's parser (8x faster than PyYAML's) under the same bounded composer."""

        def __init__(self, stream: Any) -> None:
            _CParser.__init__(self, stream)
            SafeConstructor.__init__(self)
            Resolver.__init__(self)
            self._init_limits()


def parse_yaml(text: str | bytes) -> Any:
    """Parse one YAML document with :class:`BoundedSafeLoader`. Raises ``yaml.YAMLError`` only:
    errors of the conversions behind a scalar (an integer of more digits than Python converts)
    become ``YamlLimit`` too."""
    loader = BoundedSafeLoader(text) if _CParser is None else _FastBoundedLoader(text)
    try:
        return loader.get_single_data()
    except yaml.YAMLError:
        raise
    except (ValueError, OverflowError, RecursionError, MemoryError) as e:
        raise YamlLimit(f"a value that cannot be converted ({type(e).__name__}: {str(e):.80})") from None
    finally:
        loader.dispose()


def yaml_problem(e: yaml.YAMLError) -> str:
    """One line about a YAML error: the problem and where."""
    mark = getattr(e, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
    problem = getattr(e, "problem", None) or "a syntax error"
    context = getattr(e, "context", None)
    if context and problem.startswith("but "):
        problem = f"{context} {problem}"  # "expected a single document ... but found another"
    return f"{problem}{where}"


def read_yaml(path: str | pathlib.Path, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """Read a YAML file; a missing, unreadable, oversized, non-regular, empty, malformed or
    too deeply nested file is a one-line ConfigError."""
    try:
        raw = read_limited(path, max_bytes)
        text = raw.decode("utf-8")
    except FileRefused as e:
        raise ConfigError(str(path), "", e.expected, e.got) from None
    except FileNotFoundError:
        raise ConfigError(str(path), "", "an existing file", "no such file") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ConfigError(str(path), "", "a readable UTF-8 file", type(e).__name__) from None
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as e:
        raise ConfigError(str(path), "", "valid YAML", yaml_problem(e)) from None
    if data is None:
        raise ConfigError(str(path), "", "a YAML mapping", "an empty file")
    if not isinstance(data, Mapping):
        raise ConfigError(str(path), "", "a YAML mapping at the top level", _show(data))
    return data


def load_file(cls: type, path: str | pathlib.Path) -> Any:
    """Read ``path`` and load it as dataclass ``cls``."""
    return load_section(cls, read_yaml(path), Context(path))


def to_plain(obj: Any) -> Any:
    """A loaded config as plain data (for printing resolved values)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, pathlib.Path):
        return str(obj)
    return obj
