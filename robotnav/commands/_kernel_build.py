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
    code = "from robotnav.commands._kernel_build import build; print(build(progress=print))"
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
    compiled.warm_up_all(lambda module, dt: progress(f"  {module:38s} {dt:7.2f} s (just in time)"))
    t0 = time.perf_counter()
    _mission()
    progress(f"  {'a simulated mission (lab_dynamic)':38s} {time.perf_counter() - t0:7.2f} s (just in time)")
    out: dict[tuple[str, str], list] = {}
    for key, dispatcher in compiled._REG.jit.items():
        out[key] = [cres.signature for cres in dispatcher.overloads.values()]
    return out


def _mission() -> None:
    """A short simulated mission with people: the types the stack really calls each kernel with
    (a warm-up that misses a kernel or a type would leave it to the JIT at run time)."""
    import contextlib
    import io

    from robotnav.cli import main

    with contextlib.redirect_stdout(io.StringIO()):  # the build's own output is its progress lines
        main(["--log-level", "error", "sim", "lab_dynamic", "--seed", "1"])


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
    kernels: dict[str, list] = {}
    modules = sorted({module for (module, _), sigs in signatures.items() if sigs})
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as tmp:
        # one extension per kernel module: pycc typing several modules' kernels in one library
        # failed on a literal constant that each module's own build types fine
        for part, module in enumerate(modules):
            cc = CC(compiled.extension_name(digest, part))
            cc.output_dir = tmp
            cc.target_cpu = "host"  # as the JIT does: this machine's instruction set (the digest names it)
            cc.verbose = False
            for (mod, name), sigs in sorted(signatures.items()):
                if mod != module:
                    continue
                variants: list[list] = []
                seen: list = []
                for sig in sigs:
                    specs = [_spec(t) for t in sig.args]
                    if any(s is None for s in specs) or specs in seen:  # read-only twins collapse
                        continue
                    seen.append(specs)
                    export = f"{name}__{len(variants)}"
                    cc.export(export, sig)(compiled._REG.originals[(mod, name)])
                    variants.append([part, export, specs])
                if variants:
                    kernels[compiled.export_name(mod, name)] = variants
            cc.compile()
        progress(f"  ahead-of-time extensions: {len(kernels)} kernels of {len(modules)} modules in "
                 f"{time.perf_counter() - t0:.1f} s")
        for part in range(len(modules)):
            built = compiled.part_path(digest, part)
            os.replace(pathlib.Path(tmp) / built.name, built)
        tmp_meta = pathlib.Path(tmp) / target.name
        tmp_meta.write_text(json.dumps({"parts": len(modules), "kernels": kernels}, indent=1, sort_keys=True))
        os.replace(tmp_meta, target)  # last: the build is complete
    for old in target.parent.glob("robotnav_kernels_*"):  # builds of earlier sources
        if not old.name.startswith(compiled.extension_name(digest)):
            old.unlink(missing_ok=True)
    return target
