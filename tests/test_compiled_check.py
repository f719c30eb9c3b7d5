"""The argument check in front of the ahead-of-time kernels (robotnav.core.compiled): the
generated fast check takes, for every call, the variant the general check takes, and refuses
(falls back to the JIT) whatever the general check refuses. A wrong dtype, ndim or layout would
make the extension read the wrong memory, so the check must never accept one."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from robotnav.core import compiled


class _Swapped(np.ndarray):
    pass


def _candidates() -> list:
    """Arguments of every kind the check distinguishes."""
    c = np.zeros((3, 4))
    out = [c, c.T, c[:, ::2], np.zeros(5), np.zeros(5)[::2], np.zeros((3, 4), np.float32), np.zeros(5, np.float32),
           np.zeros(5, np.int64), np.zeros(5, np.bool_), np.zeros((2, 2, 2)), np.zeros(5, ">f8"),
           np.zeros(5).view(_Swapped), np.array(np.zeros(5), dtype=np.dtype("float64", metadata={"k": 1})),
           1.5, 2, True, False, np.float64(1.5), np.float32(1.5), np.int64(2), np.int32(2), np.bool_(True),
           None, "1.0", [1.0, 2.0]]
    ro = np.zeros(5)
    ro.setflags(write=False)
    out.append(ro)
    return out


SPECS = [
    [["a", "float64", 2, True], "f"],
    [["a", "float64", 1, True], "i", "b"],
    [["a", "float32", 2, True], ["a", "float64", 1, False]],
    [["a", "int64", 1, True], "f"],
    [["a", "bool", 1, True], "i"],
    ["f", "i"],
]


@pytest.fixture
def kernels(monkeypatch):
    """A fake kernel with variants, the record of which ran, and the refusals."""
    calls: list = []
    monkeypatch.setitem(compiled._REG.originals, ("fake", "k"), lambda *a: None)
    monkeypatch.setattr(compiled._REG, "demoted", False)  # whatever an earlier test in this process did
    monkeypatch.setattr(compiled, "_demote", lambda why: calls.append(("refused", why)))
    monkeypatch.setattr(compiled, "_jit", lambda key: lambda *a: ("jit", len(a)))

    def variants(specs_list):
        return [(lambda *a, _i=i: ("variant", _i), specs) for i, specs in enumerate(specs_list)]

    return calls, variants


@pytest.mark.parametrize("specs_list", [SPECS[:1], SPECS[:2], SPECS[2:4], SPECS[4:], SPECS[3:] + SPECS[:1],
                                        [SPECS[0], [["a", "float64", 2, True], "i"]],
                                        [["f"], ["i"], ["b"]], [[]]])
def test_the_generated_check_takes_the_general_checks_variant_for_every_argument(kernels, specs_list):
    calls, variants = kernels
    general = compiled._Checked(("fake", "k"), variants(specs_list))
    fast = compiled._checked(("fake", "k"), variants(specs_list))
    assert type(fast).__call__ is not compiled._Checked.__call__  # generated
    arities = sorted({len(s) for s in specs_list})
    n_checked = 0
    for n in arities + [max(arities) + 1]:
        for args in itertools.product(_candidates(), repeat=n):
            calls.clear()
            want = general(*args)
            want_refused = list(calls)
            calls.clear()
            got = fast(*args)
            assert got == want, (args, got, want)
            assert calls == want_refused
            n_checked += 1
    assert n_checked >= len(_candidates())


def test_the_generated_check_accepts_the_built_types_and_refuses_the_rest(kernels):
    calls, variants = kernels
    fast = compiled._checked(("fake", "k"), variants([[["a", "float64", 2, True], "f", "i", "b"]]))
    a = np.zeros((3, 4))
    for ok in [(a, 1.0, 2, True), (a, np.float64(1.0), np.int64(2), np.bool_(False)), (a, 2, 2, True)]:
        assert fast(*ok) == ("variant", 0)
    assert calls == []
    for wrong in [(a.astype(np.float32), 1.0, 2, True), (a[0], 1.0, 2, True), (a.T, 1.0, 2, True),
                  (a.astype(">f8"), 1.0, 2, True), (a, 1.0, 2.0, True), (a, 1.0, True, True), (a, 1.0, 2, 1),
                  (a, 1.0, 2), (a, None, 2, True)]:
        calls.clear()
        assert fast(*wrong) == ("jit", len(wrong)), wrong
        assert [c[0] for c in calls] == ["refused"], wrong


def test_after_a_refusal_every_call_goes_to_the_jit(kernels, monkeypatch):
    calls, variants = kernels
    fast = compiled._checked(("fake", "k"), variants([["f"]]))
    assert fast(1.0) == ("variant", 0)
    monkeypatch.setattr(compiled._REG, "demoted", True)
    assert fast(1.0) == ("jit", 1)
