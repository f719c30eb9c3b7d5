"""Typed, validated loading of YAML into frozen dataclasses.

A section is a frozen dataclass whose fields are declared with :func:`param` (bounds, choices).
Loading checks, for every key: unknown keys (typos are never ignored), missing required keys,
wrong types and out-of-range values, and raises :class:`ConfigError` with one line naming the
file, the dotted key, what was expected and what was found. A section may add cross-field checks
in a ``check()`` method that raises :class:`Invalid`.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import types
import typing
from typing import Any, Literal, Mapping

import yaml

from robotnav.core.errors import ConfigError

MISSING = dataclasses.MISSING


class Invalid(Exception):
    """Raised from a section's ``check()``: ``key`` is relative to the section."""

    def __init__(self, key: str, expected: str, got: Any = None) -> None:
        super().__init__(key, expected, got)
        self.key, self.expected, self.got = key, expected, got


def param(default: Any = MISSING, *, gt: float | None = None, ge: float | None = None,
          lt: float | None = None, le: float | None = None, doc: str = "",
          default_factory: Any = MISSING) -> Any:
    """A dataclass field with numeric bounds (applied to each element of a tuple)."""
    meta = {"gt": gt, "ge": ge, "lt": lt, "le": le, "doc": doc}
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
        return repr(v)
    if isinstance(v, Mapping):
        return "a mapping"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if v is None:
        return "nothing"
    return str(v)


def _bounds_text(meta: Mapping[str, Any]) -> str:
    parts = []
    for k, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(k) is not None:
            parts.append(f"{sym} {meta[k]:g}")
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
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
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


def read_yaml(path: str | pathlib.Path) -> Any:
    """Read a YAML file; a missing, unreadable, empty or malformed file is a one-line ConfigError."""
    p = pathlib.Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(path), "", "an existing file", "no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(str(path), "", "a readable UTF-8 file", type(e).__name__) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or "a syntax error"
        raise ConfigError(str(path), "", "valid YAML", f"{problem}{where}") from None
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
