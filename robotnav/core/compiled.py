"""Compiled kernels: an ahead-of-time built extension when one matches these sources, else numba's JIT.

Every compiled loop of the stack is a plain Python function decorated with :func:`kernel` in one
of :data:`KERNEL_MODULES`. Two ways to run them:

- **ahead of time** (``robotnav warmup`` builds it once after installing, with numba's ``pycc``,
  for this machine's CPU): one extension module holds every kernel with the argument types the
  stack calls it with. A
  process that finds it imports neither numba nor LLVM: ~95 MB less resident memory (numba's
  import ~50 MB, its compiler's set-up on the first kernel ~45 MB) and ~0.8 s less start here,
  several seconds on a Pi 3B+. The GIL is released inside the kernels, as with ``nogil=True``.
- **just in time** (numba's ``njit(cache=True, nogil=True)``, its on-disk cache): when there is
  no extension, when it was built from other sources or elsewhere (its name carries a digest of
  the kernel modules' sources, of the Python, numpy and numba versions and of the CPU), or with
  ``ROBOTNAV_KERNELS=jit``.

The extension's own argument conversion does not check types (a float32 array where it was built
for float64 reads the wrong memory), so each exported kernel is called through a check of its
arguments' dtypes, dimensions and layout against what it was built for: a function generated for
its argument types, one comparison per property (about 0.1 us an array), whose misses go through
the general check (array subclasses, other scalar types). A call
that does not match, and a kernel the build did not see called, switch every kernel module to the
JIT for the rest of the process (one warning; the first such call compiles, as without the
extension). The extension lives where numba's cache does: ``$NUMBA_CACHE_DIR``, else the
package's ``__pycache__``.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import logging
import os
import pathlib
import sys
import sysconfig
from typing import Any, Callable

log = logging.getLogger(__name__)

#: every module with compiled kernels, and the function that exercises each of them with the
#: argument types the stack uses (``robotnav warmup`` runs them; the build reads the types off)
KERNEL_MODULES: dict[str, str] = {
    "robotnav.planning._kernels": "robotnav.planning:warm_up",
    "robotnav.localization._kernels": "robotnav.localization._kernels:warm_up",
    "robotnav.localization.beam_check": "robotnav.localization.beam_check:warm_up",
    "robotnav.localization._ekf_kernels": "robotnav.localization._ekf_kernels:warm_up",
    "robotnav.sim.raycast": "robotnav.sim.raycast:warm_up",
    "robotnav.control.fused": "robotnav.control.fused:warm_up",
    "robotnav.control._safety_kernel": "robotnav.control._safety_kernel:warm_up",
    "robotnav.navigation._room_kernel": "robotnav.navigation._room_kernel:warm_up",
    "robotnav.navigation._path_kernels": "robotnav.navigation._path_kernels:warm_up",
    "robotnav.perception._scan_kernels": "robotnav.perception._scan_kernels:warm_up",
    "robotnav.perception._costmap_kernels": "robotnav.perception._costmap_kernels:warm_up",
    "robotnav.perception._track_kernels": "robotnav.perception._track_kernels:warm_up",
}
BUILD_MODULE = "robotnav.commands._kernel_build"  # the build (an application: it runs a mission)
MODE_ENV = "ROBOTNAV_KERNELS"  # "auto" (default), "jit", or "aot" (the extension or an error)
_PACKAGE = pathlib.Path(__file__).resolve().parents[1]


class _Registry:
    """The process's kernels: the Python originals, what each name is bound to, and the extension."""

    def __init__(self) -> None:
        self.originals: dict[tuple[str, str], Callable] = {}
        self.options: dict[tuple[str, str], dict] = {}  # njit's options beyond cache and nogil
        self.bound: dict[int, tuple[str, str]] = {}  # id(what a module holds) -> (module, name)
        self.jit: dict[tuple[str, str], Any] = {}
        self.extension: list | None = None  # the build's extension modules
        self.manifest: dict[str, list] = {}
        self.loaded = False
        self.demoted = False


_REG = _Registry()  # one per process, as numba's own dispatchers are


def digest() -> str:
    """A digest of the kernels' sources, of the build's and of what their machine code depends on."""
    h = hashlib.sha256()
    for name in sorted(KERNEL_MODULES) + [BUILD_MODULE]:  # the kernels and how they are built
        h.update(name.encode() + b"\0" + _source_path(name).read_bytes() + b"\0")
    import numpy

    numba_spec = importlib.util.find_spec("numba")
    numba_version = ""
    if numba_spec is not None and numba_spec.origin:  # without importing numba
        version_file = pathlib.Path(numba_spec.origin).with_name("_version.py")
        numba_version = version_file.read_text() if version_file.exists() else numba_spec.origin
    h.update(f"{sys.version}|{numpy.__version__}|{numba_version}|{sysconfig.get_platform()}".encode())
    h.update(_cpu_identity())  # built for this CPU's instruction set: not for a copy elsewhere
    return h.hexdigest()[:16]


def _cpu_identity() -> bytes:
    """The CPU's model and instruction-set lines of ``/proc/cpuinfo`` (empty where there is none)."""
    try:
        with open("/proc/cpuinfo", "rb") as f:
            lines = f.read().split(b"\n\n")[0].splitlines()
    except OSError:
        return b""
    keep = (b"model name", b"flags", b"Features", b"CPU part", b"CPU implementer")
    return b"\n".join(line for line in lines if line.split(b":")[0].strip() in keep)


def _source_path(module: str) -> pathlib.Path:
    parts = module.split(".")
    assert parts[0] == "robotnav"
    return _PACKAGE.joinpath(*parts[1:]).with_suffix(".py")


def cache_dir() -> pathlib.Path:
    """Where the extension is built and looked for: numba's cache directory."""
    configured = os.environ.get("NUMBA_CACHE_DIR")
    return pathlib.Path(configured) if configured else _PACKAGE / "__pycache__"


def extension_name(d: str | None = None, part: int | None = None) -> str:
    """The name of the build for these sources; with ``part``, of its ``part``-th extension."""
    base = f"robotnav_kernels_{d or digest()}"
    return base if part is None else f"{base}_{part}"


def extension_path(d: str | None = None) -> pathlib.Path:
    """The build's manifest: which kernels each of its extensions holds, for which argument types
    (written last: a build is complete when it is there)."""
    return cache_dir() / (extension_name(d) + ".json")


def part_path(d: str, part: int) -> pathlib.Path:
    return cache_dir() / (extension_name(d, part) + (sysconfig.get_config_var("EXT_SUFFIX") or ".so"))


def export_name(module: str, name: str) -> str:
    return f"{module.replace('.', '_')}__{name}"


def warm_up_all(done: Callable[[str, float], None] = lambda module, seconds: None) -> float:
    """Run every kernel module's ``warm_up()`` (compiles, loads from the cache, or touches the
    extension); ``done(module, seconds)`` after each. A kernel module missing from this install is
    skipped. Returns the seconds in all."""
    import time

    total = 0.0
    for module, target in KERNEL_MODULES.items():
        mod_name, _, fn_name = target.partition(":")
        try:
            fn = getattr(importlib.import_module(mod_name), fn_name)
        except ModuleNotFoundError as e:
            if e.name == mod_name:
                continue
            raise
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        total += dt
        done(module, dt)
    return total


def mode() -> str:
    m = os.environ.get(MODE_ENV, "auto") or "auto"
    if m not in ("auto", "jit", "aot"):
        raise RuntimeError(f"{MODE_ENV}={m}: expected auto, jit or aot")
    return m


def _load() -> None:
    if _REG.loaded:
        return
    _REG.loaded = True
    m = mode()
    if m == "jit":
        return
    path = extension_path()
    if not path.exists():
        if m == "aot":
            raise RuntimeError(f"{MODE_ENV}=aot: no compiled kernels at {path} (run robotnav warmup)")
        return
    d = digest()
    try:
        manifest = json.loads(path.read_text())
        parts = []
        for k in range(int(manifest["parts"])):
            name, where = extension_name(d, k), str(part_path(d, k))
            loader = importlib.machinery.ExtensionFileLoader(name, where)
            spec = importlib.util.spec_from_loader(name, loader)
            assert spec is not None
            ext = importlib.util.module_from_spec(spec)
            loader.exec_module(ext)
            parts.append(ext)
    except (OSError, ImportError, ValueError, KeyError, AssertionError) as e:
        if m == "aot":
            raise
        log.warning("compiled kernels at %s unusable (%s): compiling them just in time", path, e)
        return
    _REG.extension, _REG.manifest = parts, manifest["kernels"]


def using_extension() -> bool:
    """True while the kernels run from the ahead-of-time extension."""
    _load()
    return _REG.extension is not None and not _REG.demoted


def kernel(fn: Callable | None = None, **options: Any) -> Any:
    """Decorate a kernel (``@kernel``, or ``@kernel(inline="always")`` with more of njit's options):
    the extension's compiled function (behind its argument check) when there is one, else
    numba's ``njit(cache=True, nogil=True, **options)``."""
    if fn is None:
        return lambda f: kernel(f, **options)
    key = (fn.__module__, fn.__name__)
    _REG.originals[key] = fn
    _REG.options[key] = options
    if using_extension():
        parts = _REG.extension or []
        entry = _REG.manifest.get(export_name(*key))  # [[part, exported name, argument types], ...]
        bound: Any = (_checked(key, [(getattr(parts[k], e), specs) for k, e, specs in entry]) if entry
                      else _Unbuilt(key))
    else:
        bound = _jit(key)
    _REG.bound[id(bound)] = key
    return bound


def _jit(key: tuple[str, str]) -> Any:
    if key not in _REG.jit:
        from numba import njit

        _REG.jit[key] = njit(cache=True, nogil=True, **_REG.options[key])(_REG.originals[key])
    return _REG.jit[key]


def _demote(why: str) -> None:
    """Every kernel module back to the JIT: rebind each module-level name that holds an extension
    kernel to its numba dispatcher (a kernel calling another must find a dispatcher there)."""
    if _REG.demoted:
        return
    _REG.demoted = True
    log.warning("compiled kernels: %s; every kernel is compiled just in time from now on", why)
    for module in KERNEL_MODULES:
        mod = sys.modules.get(module)
        if mod is None:
            continue
        for name, value in list(vars(mod).items()):
            key = _REG.bound.get(id(value))
            if key is not None and isinstance(value, (_Checked, _Unbuilt)):
                setattr(mod, name, _jit(key))


# a built argument type, in the manifest: "f" float, "i" integer, "b" bool, ["a", dtype, ndim, C?]
class _Checked:
    """An extension kernel behind a check that its arguments are what it was built for (one or
    more variants: the argument types of each, and the compiled function for them)."""

    __slots__ = ("key", "variants", "__name__", "__wrapped__")

    def __init__(self, key: tuple[str, str], variants: list[tuple[Callable, list]]) -> None:
        self.key = key
        self.__name__, self.__wrapped__ = key[1], _REG.originals[key]
        self.variants = tuple((fn, tuple(_check(s) for s in specs)) for fn, specs in variants)

    def __call__(self, *args: Any) -> Any:
        if not _REG.demoted:
            n = len(args)
            for fn, checks in self.variants:
                if n == len(checks) and all(map(_accepts, checks, args)):
                    return fn(*args)
            self._refuse(args)
        return _jit(self.key)(*args)

    def _refuse(self, args: tuple) -> None:
        _demote(f"{'.'.join(self.key)} called with {_describe(args)}, not the types it was built for")


def _checked(key: tuple[str, str], variants: list[tuple[Callable, list]]) -> _Checked:
    """A :class:`_Checked` whose ``__call__`` is generated for its variants: for each in turn, a
    fast test that only ever accepts what :func:`_accepts` accepts (an exact ``ndarray`` whose
    dtype is the built one (by identity first: an array a kernel returned has a dtype object of
    its own), its ndim, its C-contiguity; a scalar of exactly
    ``float`` or ``numpy.float64``, ``int`` or ``numpy.int64``, ``bool`` or ``numpy.bool_``), then,
    if that fails, :func:`_accepts` itself; so each call takes the variant the general check would
    take, and refuses what it refuses."""
    import numpy as np

    checked = tuple((fn, tuple(_check(s) for s in specs)) for fn, specs in variants)  # as _Checked's
    ns: dict[str, Any] = {"_REG": _REG, "_accepts": _accepts, "_jit": _jit, "_nd": np.ndarray, "_all": all,
                          "_map": map, "_len": len, "_type": type}
    lines = ["def __call__(self, *args):", "    if not _REG.demoted:", "        n = _len(args)"]
    exact = {float: frozenset((float, np.float64)), int: frozenset((int, np.int64)),
             bool: frozenset((bool, np.bool_))}
    for i, (fn, checks) in enumerate(checked):
        ns[f"_fn{i}"], ns[f"_checks{i}"] = fn, checks
        names = [f"a{j}" for j in range(len(checks))]
        tests = []
        for j, (a, chk) in enumerate(zip(names, checks, strict=True)):
            ns[f"_t{i}_{j}"] = exact[chk[1][0]] if chk[0] is None else chk[0]  # the scalar types, or the dtype
            if chk[0] is None:
                tests.append(f"_type({a}) in _t{i}_{j}")
            else:
                tests.append(f"_type({a}) is _nd and ({a}.dtype is _t{i}_{j} or {a}.dtype == _t{i}_{j})"
                             f" and {a}.ndim == {chk[1]}"
                             + (f" and {a}.flags.c_contiguous" if chk[2] else ""))
        lines.append(f"        if n == {len(checks)}:")
        if names:
            lines.append(f"            {', '.join(names)}, = args")
        lines += [f"            if {' and '.join(tests) or 'True'}:", f"                return _fn{i}(*args)",
                  f"            if _all(_map(_accepts, _checks{i}, args)):", f"                return _fn{i}(*args)"]
    lines += ["        self._refuse(args)", "    return _jit(self.key)(*args)"]
    exec("\n".join(lines), ns)  # the source is made of names and the built types' ndims only
    cls = type(f"_Checked_{key[1]}", (_Checked,), {"__slots__": (), "__call__": ns["__call__"]})
    return cls(key, variants)


def _check(spec: Any) -> tuple:
    """A built argument type as a check: ``(dtype, ndim, must be C-contiguous)`` for an array,
    ``(None, accepted types)`` for a scalar."""
    import numpy as np

    if isinstance(spec, list):
        return (np.dtype(spec[1]), int(spec[2]), bool(spec[3]))
    if spec == "f":
        return (None, (float, int, np.floating, np.integer))
    if spec == "i":
        return (None, (int, np.integer))
    return (None, (bool, np.bool_))


def _accepts(check: tuple, a: Any) -> bool:
    if check[0] is None:
        return isinstance(a, check[1]) and not (a.__class__ is bool and check[1][0] is int)
    dtype = getattr(a, "dtype", None)  # (None == dtype("float64") is True: numpy reads None as float64)
    return (dtype is not None and dtype == check[0] and getattr(a, "ndim", None) == check[1]
            and (not check[2] or a.flags.c_contiguous))


class _Unbuilt:
    """A kernel the extension does not have (the build never saw it called from Python)."""

    __slots__ = ("key", "__name__")

    def __init__(self, key: tuple[str, str]) -> None:
        self.key, self.__name__ = key, key[1]

    def __call__(self, *args: Any) -> Any:
        _demote(f"{'.'.join(self.key)} is not in the ahead-of-time build")
        return _jit(self.key)(*args)


def _describe(args: tuple) -> str:
    return "(" + ", ".join(f"{a.dtype}[{a.ndim}d{'' if a.flags.c_contiguous else ', strided'}]"
                           if hasattr(a, "dtype") and hasattr(a, "flags") else type(a).__name__
                           for a in args) + ")"
