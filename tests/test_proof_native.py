"""Tests of :mod:`tolalloc.proof.native` (the interval rules compiled to C).

Independent reference: the numpy one-by-one evaluation of :mod:`tolalloc.proof.intervals`
(``IntervalFunction._evaluate_each``), whose soundness ``tests/test_proof_intervals.py``
checks against casadi's point values and exact rational arithmetic. The compiled rules repeat
its floating-point operations one for one, so without ``sin`` and ``cos`` (a library's) the
enclosures must be equal bit for bit; with them, within a few ulps, and still enclosing
casadi's values.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tolalloc.certification import block_enclosure
from tolalloc.errormodel import WorkspaceBox, error_model
from tolalloc.problem import load_problem
from tolalloc.proof import native
from tolalloc.proof.intervals import IntervalFunction

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(native._library() is None, reason="no C compiler")

X = ca.SX.sym("x", 3)
UNARY = [lambda a: -a, lambda a: a * a, lambda a: a + a, lambda a: ca.sqrt(a),
         lambda a: 1 / a, ca.fabs]
BINARY = [lambda a, b: a + b, lambda a, b: a - b, lambda a, b: a * b, lambda a, b: a / b]
CONSTANTS = [0.0, -0.0, 1.0, -2.5, 3.0, 1e-310, 1e200, -1e200]


def trees(depth: int, unary: list) -> st.SearchStrategy:
    """Random expressions of the compiled rules in the three variables, constants included."""
    leaf = st.one_of(st.sampled_from([X[0], X[1], X[2]]),
                     st.sampled_from(CONSTANTS).map(ca.SX),
                     st.floats(-3.0, 3.0).map(ca.SX))
    if depth == 0:
        return leaf
    sub = trees(depth - 1, unary)
    return st.one_of(
        leaf,
        st.tuples(st.sampled_from(unary), sub).map(lambda t: t[0](t[1])),
        st.tuples(st.sampled_from(BINARY), sub, sub).map(lambda t: t[0](t[1], t[2])))


def random_boxes(seed: int, n_box: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-2.0, 2.0, (n_box, 3))
    hi = lo + rng.uniform(0.0, 1.5, (n_box, 3)) * (rng.random((n_box, 3)) < 0.9)
    return lo, hi


def compiled_and_numpy(function: IntervalFunction, lo: np.ndarray, hi: np.ndarray):
    scratch = np.zeros((lo.shape[0], function.n_out))
    assert function._run_native(lo, hi, scratch, scratch.copy()), "the compiled rules serve"
    compiled = function.with_smoothness(lo, hi)
    reference = function._evaluate_each(lo, hi, track_jumps=True)
    return compiled, reference


@settings(max_examples=80, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2**31), n_box=st.sampled_from([2, 5, 40, 900]))
def test_compiled_rules_equal_the_numpy_rules_bit_for_bit(data: st.DataObject, seed: int,
                                                         n_box: int) -> None:
    expression = ca.vertcat(*(data.draw(trees(4, UNARY)) for _ in range(3)))
    function = IntervalFunction(ca.Function("f", [X], [expression]))
    lo, hi = random_boxes(seed, n_box)
    compiled, reference = compiled_and_numpy(function, lo, hi)
    for a, b in zip(compiled, reference, strict=True):
        np.testing.assert_array_equal(a, b)


@settings(max_examples=40, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2**31))
def test_compiled_sin_and_cos_are_within_ulps_of_numpy_and_enclose_casadi(
        data: st.DataObject, seed: int) -> None:
    expression = ca.vertcat(*(data.draw(trees(3, [*UNARY, ca.sin, ca.cos])) for _ in range(2)),
                            ca.sin(X[0]) * ca.cos(X[1] + X[2]))
    casadi_function = ca.Function("f", [X], [expression])
    function = IntervalFunction(casadi_function)
    lo, hi = random_boxes(seed, 64)
    (c_lo, c_hi, smooth), (r_lo, r_hi, _) = compiled_and_numpy(function, lo, hi)
    assert np.all(smooth)
    np.testing.assert_allclose(c_lo, r_lo, rtol=1e-13, atol=1e-300)
    np.testing.assert_allclose(c_hi, r_hi, rtol=1e-13, atol=1e-300)
    rng = np.random.default_rng(seed)
    for _ in range(8):  # casadi's values at points of each box lie inside
        points = lo + (hi - lo) * rng.random(lo.shape)
        values = np.array(casadi_function(points.T)).T
        ok = np.isnan(values) | ((c_lo <= values) & (values <= c_hi))
        assert np.all(ok)


def test_special_cases_equal_the_numpy_rules() -> None:
    """Division and inverse across zero, square roots of negative boxes, products with an
    exact zero, overflow to infinity and subnormal results."""
    x = X
    expression = ca.vertcat(
        x[0] / x[1], 1 / x[1], ca.sqrt(x[2]), 0 * x[0], x[0] * 0.0 + 3, x[0] * -2.0,
        x[0] / -4.0, x[0] / 0.0, (x[0] * 1e200) * (x[1] * 1e200), x[2] * 1e-310,
        -ca.sqrt(x[0] * x[0] + 1e-320), ca.fabs(x[1] - x[2]) - (x[1] - x[2]) ** 2)
    function = IntervalFunction(ca.Function("special", [X], [expression]))
    lo = np.array([[-1.0, -1.0, -2.0], [0.5, 0.0, -1.0], [-3.0, 2.0, 0.0], [1.0, -0.5, -0.0]])
    hi = np.array([[1.0, 1.0, -1.0], [2.0, 3.0, 4.0], [-1.0, 2.5, 1e-300], [1.0, 0.0, 0.0]])
    compiled, reference = compiled_and_numpy(function, lo, hi)
    for a, b in zip(compiled, reference, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.isinf(compiled[0][0, 0]) and np.isinf(compiled[1][0, 1])  # across zero


@pytest.mark.parametrize(("problem", "label"), [("femoral_neck", "axis.angle"),
                                                ("six_joint_arm", "tool_point.norm")])
def test_the_flagship_and_arm_enclosures_are_the_numpy_ones(problem: str, label: str) -> None:
    """The Taylor-form Jacobian functions the proofs evaluate (the flagship's line angle, the
    six-joint arm's tool point: thousands of instructions, sin and cos)."""
    loaded = load_problem(ROOT / "problems" / f"{problem}.toml")
    model = error_model(loaded)
    box = WorkspaceBox.of(loaded)
    component = next(c for c in model.components if c.label == label)
    dependencies, enclosure = block_enclosure(
        model, box, list(component.rows), [int(c) for c in model.component_columns(component)])
    assert enclosure is not None
    function = enclosure.enclosure.box_function
    rng = np.random.default_rng(3)
    lower, upper = box.lower[dependencies], box.upper[dependencies]
    lo = lower + (upper - lower) * rng.random((300, len(dependencies)))
    hi = np.minimum(lo + (upper - lower) * 0.05 * rng.random(lo.shape), upper)
    (c_lo, c_hi, c_smooth), (r_lo, r_hi, r_smooth) = compiled_and_numpy(function, lo, hi)
    np.testing.assert_allclose(c_lo, r_lo, rtol=1e-13, atol=1e-300)
    np.testing.assert_allclose(c_hi, r_hi, rtol=1e-13, atol=1e-300)
    np.testing.assert_array_equal(c_smooth, r_smooth)


def test_programs_with_jumps_and_fixed_columns_keep_the_numpy_rules() -> None:
    with_jump = IntervalFunction(ca.Function("j", [X], [ca.sign(X[0]) * X[1]]))
    assert not with_jump._run_native(np.zeros((3, 3)), np.ones((3, 3)),
                                     np.zeros((3, 1)), np.zeros((3, 1)))
    assert with_jump._native is None
    product = IntervalFunction(ca.Function("p", [X], [X[0] * X[1] + X[2]]))
    lo, hi = random_boxes(0, 1000)
    lo[:, 1] = hi[:, 1] = 0.0  # fixed: the one-by-one rules take it as the scalar 0
    assert not product._run_native(lo, hi, np.zeros((1000, 1)), np.zeros((1000, 1)))
    np.testing.assert_array_equal(product(lo, hi)[0], product._evaluate_each(
        lo, hi, track_jumps=False)[0])


def test_compiling_is_switched_off_and_leaves_no_files(monkeypatch: pytest.MonkeyPatch,
                                                       tmp_path) -> None:
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(tempfile, "tempdir", None)
    from tolalloc.compiled import compile_library

    assert compile_library("int answer(void) { return 42; }", "answer").answer() == 42
    assert os.listdir(tmp_path) == []
    monkeypatch.setenv("TOLALLOC_JIT", "0")
    assert compile_library("int answer(void) { return 42; }", "answer") is None
    monkeypatch.delenv("TOLALLOC_JIT")
    assert compile_library("this is not C", "broken") is None
    assert os.listdir(tmp_path) == []


def test_a_background_compilation_cleans_up_whether_or_not_it_is_awaited(tmp_path) -> None:
    """The library is loaded and its directory removed by the compilation's own thread; a
    process that exits while the compiler runs stops it and leaves nothing (run as a child
    with a private TMPDIR)."""
    script = (
        "import sys, time\n"
        "from tolalloc.compiled import start_library\n"
        "pending = start_library('int answer(void) { return 42; }', 'answer')\n"
        "if sys.argv[1] == 'wait':\n"
        "    deadline = time.monotonic() + 60\n"
        "    while pending._ready.is_set() is False and time.monotonic() < deadline:\n"
        "        time.sleep(0.01)\n"
        "    assert pending.result().answer() == 42\n")
    for how in ("wait", "exit at once"):
        done = subprocess.run([sys.executable, "-c", script, how], capture_output=True,
                              text=True, timeout=120,
                              env={**os.environ, "TMPDIR": str(tmp_path)})
        assert done.returncode == 0, done.stderr
        assert os.listdir(tmp_path) == []


def test_only_the_main_process_compiles_ahead(monkeypatch: pytest.MonkeyPatch) -> None:
    """A worker process (which may be stopped without its exit handlers) compiles when its
    first proof needs the kernel, not ahead."""
    import multiprocessing

    monkeypatch.setattr(native, "_LIBRARY", [])
    monkeypatch.setattr(native, "_PENDING", {})
    monkeypatch.setattr(multiprocessing, "parent_process", lambda: object())
    native.start_compiling()
    assert native._PENDING == {}
    native.start_compiling(background=False)
    pending = native._PENDING[os.getpid()]
    assert pending is not None and pending.result() is not None


def test_options_the_compiler_rejects_give_way_to_portable_ones(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from tolalloc import compiled

    source = "int answer(void) { return 42; }"
    monkeypatch.setattr(compiled, "C_OPTIONS", (("-fno-such-option-here",), ("-O2",)))
    assert compiled.compile_library(source, "answer").answer() == 42
    monkeypatch.setattr(compiled, "C_OPTIONS", (("-fno-such-option-here",),))
    assert compiled.compile_library(source, "answer") is None


@pytest.mark.parametrize(("n", "d", "k", "shared"), [(9, 4, 2881, True), (24, 6, 25, False),
                                                     (3, 1, 321, True), (111, 7, 193, False)])
def test_compiled_support_bounds_equal_the_numpy_form(n: int, d: int, k: int,
                                                      shared: bool) -> None:
    """The centred support bounds of vector errors (tolalloc.proof.bounds._CentredSupport):
    the compiled kernel sums the same terms in another order, within the same rounding
    allowances, so the two agree to a few ulps."""
    from tolalloc.proof.bounds import _CentredSupport

    rng = np.random.default_rng(n + d)
    boxes = 40
    support = _CentredSupport(rng.normal(size=(boxes, 3, n)),
                              np.abs(rng.normal(size=(boxes, 3, n))) * 0.3,
                              rng.normal(size=(boxes, 3, n, d)),
                              np.abs(rng.normal(size=(boxes, d))) * 0.1,
                              np.abs(rng.normal(size=n)))
    chosen = rng.permutation(boxes)[:25]
    w = rng.normal(size=(1 if shared else chosen.size, k, 3))
    w /= np.linalg.norm(w, axis=2, keepdims=True)
    compiled = native.centred_support(w, chosen, support._parts(), support.tu)
    assert compiled is not None
    reference = np.concatenate([support._chunk(w if shared else w[i:i + 1], chosen[i:i + 1], k)
                                for i in range(chosen.size)])
    np.testing.assert_allclose(compiled, reference, rtol=1e-14, atol=0)
    assert np.array_equal(support(w, chosen), compiled)  # what the bounds use


@pytest.mark.parametrize(("n", "rows", "shared"), [(24, 3, True), (111, 6, False), (1, 3, True)])
def test_compiled_point_zonotopes_equal_the_numpy_form(monkeypatch: pytest.MonkeyPatch, n: int,
                                                       rows: int, shared: bool) -> None:
    """The midpoint zonotopes and their support values at vertex enclosures
    (tolalloc.proof.bounds._point_parts, _supports): the compiled kernels sum the same terms in
    another order within the same allowances, and the refined bounds agree to a few ulps."""
    from tolalloc.proof import bounds

    rng = np.random.default_rng(n + rows)
    mid = rng.normal(size=(300, n * rows))
    mid[:5] = 0.0  # zonotopes without a non-zero entry
    rad = np.abs(rng.normal(size=mid.shape)) * 1e-9
    mid[7, -1] = np.inf  # an unbounded enclosure
    t = np.abs(rng.normal(size=n))
    rows3 = np.array([0, 1, rows - 1]) if rows > 3 else np.arange(3)
    columns = np.arange(n)
    compiled = native.point_parts(mid, rad, rows, rows3, columns, t)
    assert compiled is not None
    monkeypatch.setattr(bounds, "point_parts", lambda *args: None)
    reference = bounds._point_parts(mid, rad, rows, rows3, columns, t)
    for got, want in zip(compiled, reference, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=0)
    weighted, _, err, _, _ = reference
    table, _ = bounds.direction_grid(4)
    index = None if shared else rng.integers(0, table.shape[0], size=(300, 17))
    got = native.point_support(weighted, table, index, err)
    monkeypatch.setattr(bounds, "point_support", lambda *args: None)
    want = bounds._supports(weighted, table, index, err)
    # A support value near zero comes from cancelling products: the orders differ by
    # rounding there, within the allowance err that both add.
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=float(err.max()))
    numpy_bounds = bounds.vector_worst_case_bounds_refined(mid, rad, t, rows3)
    monkeypatch.undo()
    np.testing.assert_allclose(bounds.vector_worst_case_bounds_refined(mid, rad, t, rows3),
                               numpy_bounds, rtol=1e-13, atol=0)


def test_directories_that_stopped_processes_left_are_removed(monkeypatch: pytest.MonkeyPatch,
                                                             tmp_path) -> None:
    """A process killed while it compiles (SIGKILL, or a worker terminated) cannot clean up:
    the next compilation removes such directories, once their process is gone and they are
    older than STALE_AFTER, and nothing else."""
    from tolalloc import compiled

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True)
    dead = int(child.stdout)  # that process has ended
    old = os.stat(tmp_path).st_mtime - 3600
    names = {f"tolalloc-jit-{dead}-old": (old, False), f"tolalloc-jit-{dead}-new": (None, True),
             f"tolalloc-jit-{os.getpid()}-mine": (old, True), "tolalloc-jit-x-other": (old, True),
             "someone-elses": (old, True)}
    for name, (mtime, _) in names.items():
        (tmp_path / name).mkdir()
        if mtime is not None:
            os.utime(tmp_path / name, (mtime, mtime))
    compiled.remove_stale_directories()
    assert {p.name for p in tmp_path.iterdir()} == {n for n, (_, kept) in names.items() if kept}


def test_a_hung_compiler_is_stopped(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """A compiler that takes longer than COMPILE_SECONDS is stopped with its subprocesses and
    the numpy rules serve; nothing is left behind."""
    from tolalloc import compiled

    hang = tmp_path / "hang.sh"
    hang.write_text("#!/bin/sh\nsleep 30\n")
    hang.chmod(0o755)
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    monkeypatch.setenv("CC", str(hang))
    monkeypatch.setattr(compiled, "COMPILE_SECONDS", 0.5)
    monkeypatch.setattr(compiled, "C_OPTIONS", (("-O2",),))
    pending = compiled.start_library("int answer(void) { return 42; }", "answer")
    assert pending is not None and pending.result() is None
    assert pending._process.returncode is not None  # stopped, not left running
    assert os.listdir(private) == []


def test_compiled_midpoints_and_radii_equal_the_numpy_form_bit_for_bit() -> None:
    """tolalloc.proof.rounding._mid_rad is the reference: the compiled pass does the same
    operations, so every midpoint and radius is the same double, NaN where numpy's is (an
    unbounded end), zeros kept exact and subnormal differences as they are."""
    from tolalloc.proof.rounding import _mid_rad

    rng = np.random.default_rng(3)
    lo = rng.normal(size=(200, 37)) * 10.0 ** rng.integers(-300, 300, size=(200, 37))
    hi = lo + np.abs(rng.normal(size=lo.shape)) * 10.0 ** rng.integers(-320, 3, size=lo.shape)
    lo[0, :4], hi[0, :4] = [0.0, -np.inf, 1.0, 5e-324], [0.0, np.inf, np.inf, 1e-323]
    lo[1, :3], hi[1, :3] = [-np.inf, np.nan, 2.0], [-1.0, 1.0, np.nan]
    compiled = native.mid_rad(lo, hi)
    assert compiled is not None
    with np.errstate(invalid="ignore", over="ignore"):
        reference = _mid_rad(lo, hi)
    for got, want in zip(compiled, reference, strict=True):
        np.testing.assert_array_equal(got, want)  # NaN where NaN, else the same double
        assert np.array_equal(np.signbit(got), np.signbit(want))
