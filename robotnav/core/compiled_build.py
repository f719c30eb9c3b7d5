"""Build the ahead-of-time kernel extension (:mod:`robotnav.core.compiled`) with numba's ``pycc``.

:func:`build` runs in a child process whose kernels are numba's JIT: it runs every kernel module's
``warm_up()`` (which calls each kernel with the argument types the stack uses), reads the types
each kernel was compiled for off its dispatcher, and exports one function per kernel and type into
one extension, compiled for this machine's CPU with the GIL released, as ``njit(nogil=True)``
does. The extension and its
manifest (the argument types of each export, for the call-time check) are written to a temporary
name and renamed into place, so a process starting meanwhile finds the old state or the new one.
"""

from __future__ import annotations

import importlib
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable

from robotnav.core import compiled


def build_in_child(timeout_s: float = 1800.0) -> tuple[pathlib.Path, str]:
    """Build in a fresh interpreter (its kernels JIT whatever this process uses): the extension's
    path and the build's progress lines. RuntimeError (one line: the build's last) if it fails."""
    env = dict(os.environ, **{compiled.MODE_ENV: "jit"})
    code = "from robotnav.core.compiled_build import build; print(build(progress=print))"
    try:
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                              timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"building the compiled kernels took over {timeout_s:.0f} s") from None
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"building the compiled kernels failed: {tail}")
    lines = proc.stdout.splitlines(keepends=True)
    return pathlib.Path(lines[-1].strip()), "".join(lines[:-1])


def _spec(t: Any) -> Any:
    """A numba argument type as the manifest's argument type, None if it cannot be exported."""
    from numba.core import types

    if isinstance(t, types.Array):
        return ["a", str(t.dtype), t.ndim, t.layout == "C"]
    if isinstance(t, types.Boolean):
        return "b"
    if isinstance(t, types.Integer):
        return "i"
    if isinstance(t, types.Float):
        return "f"
    return None


def collect(progress: Callable[[str], None] = lambda s: None) -> dict[tuple[str, str], list]:
    """Run every warm-up; the signatures (with return types) each kernel was compiled for."""
    if compiled.using_extension():
        raise RuntimeError("collect() needs the JIT kernels (ROBOTNAV_KERNELS=jit)")
    for module, target in compiled.KERNEL_MODULES.items():
        mod_name, _, fn_name = target.partition(":")
        t0 = time.perf_counter()
        getattr(importlib.import_module(mod_name), fn_name)()
        progress(f"  {module:34s} {time.perf_counter() - t0:7.2f} s (just in time)")
    out: dict[tuple[str, str], list] = {}
    for key, dispatcher in compiled._REG.jit.items():
        out[key] = [cres.signature for cres in dispatcher.overloads.values()]
    return out


def build(progress: Callable[[str], None] = lambda s: print(s, file=sys.stderr)) -> pathlib.Path:
    """Build the extension for the current sources; returns its path."""
    import numba.pycc.compiler as pycc_compiler
    from numba.pycc import CC

    class _GilFree(pycc_compiler.Flags):  # pycc has no nogil option: release the GIL as njit(nogil=True)
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.release_gil = True  # type: ignore[assignment]  # numba's Option descriptor

    pycc_compiler.Flags = _GilFree  # type: ignore[misc]  # this build process only
    signatures = collect(progress)
    digest = compiled.digest()
    target = compiled.extension_path(digest)
    target.parent.mkdir(parents=True, exist_ok=True)
    manifest: dict[str, list] = {}
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as tmp:
        cc = CC(compiled.extension_name(digest))
        cc.output_dir = tmp
        cc.target_cpu = "host"  # as the JIT does: this machine's instruction set (the digest names it)
        cc.verbose = False
        for (module, name), sigs in sorted(signatures.items()):
            variants: list[list] = []
            seen: list = []
            for sig in sigs:
                specs = [_spec(t) for t in sig.args]
                if any(s is None for s in specs) or specs in seen:  # read-only twins collapse
                    continue
                seen.append(specs)
                export = f"{compiled.export_name(module, name)}__{len(variants)}"
                cc.export(export, sig)(compiled._REG.originals[(module, name)])
                variants.append([export, specs])
            if variants:
                manifest[compiled.export_name(module, name)] = variants
        t0 = time.perf_counter()
        cc.compile()
        progress(f"  ahead-of-time extension: {len(manifest)} kernels in {time.perf_counter() - t0:.1f} s")
        built = pathlib.Path(tmp) / target.name
        meta = target.with_suffix(".json")
        tmp_meta = pathlib.Path(tmp) / meta.name
        tmp_meta.write_text(json.dumps(manifest, indent=1, sort_keys=True))
        os.replace(tmp_meta, meta)
        os.replace(built, target)
    for old in target.parent.glob("robotnav_kernels_*"):  # builds of earlier sources
        if not old.name.startswith(target.name.split(".")[0] + "."):
            old.unlink(missing_ok=True)
    return target
