"""Fuzzing the ``rust_tools`` entry points (issue 12): arrays of any small shape and dtype, NaN,
infinities, huge and tiny values, out-of-range parameters. Every call returns or raises a clear
Python error (a ``RustToolsError`` or the binding layer's ``TypeError`` / ``OverflowError``): it
never aborts the interpreter (a Rust panic would surface as ``pyo3_runtime.PanicException``, which
is none of those), never runs longer than :data:`CALL_BOUND_S`, and a point it accepts is placed in
its own cell or counted as dropped, never moved. Each test is bounded (fixed ``max_examples``,
``deadline``), so the whole file runs in seconds.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from datetime import timedelta
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import rust_tools
from graph.config import MappingConfig

MAP = MappingConfig().map_params()

#: the errors a call may raise on bad input
CLEAR_ERRORS = (rust_tools.RustToolsError, TypeError, OverflowError)
#: the longest a single call may take (the inputs below are at most a few thousand elements)
CALL_BOUND_S = 2.0
_PLAN = MappingConfig().plan_params()
FUZZ = settings(
    max_examples=120,
    deadline=timedelta(seconds=3),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    derandomize=True,
)

#: floats a user (or a broken pipeline) can hand in: NaN, infinities, huge, tiny, subnormal
WILD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, -0.0, 1e-300, 5e-324, 1e-45, 1e17, 4.7e17, 1e30, -1e30, 3.4e38, 1e308]),
    st.floats(-20.0, 20.0),
)
WILD32 = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([0.0, 1e-45, 1e-38, 4.7e17, 1e30, -1e30, 3.4e38]),
    st.floats(-20.0, 20.0, width=32),
)
WILD_INT = st.one_of(st.integers(-(2**70), 2**70), st.integers(-3, 300))


def _call(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """Runs one call: a result, or None after a clear error; never longer than the bound."""
    t0 = time.perf_counter()
    try:
        return fn(*args, **kwargs)
    except CLEAR_ERRORS:
        return None
    finally:
        elapsed = time.perf_counter() - t0
        assert elapsed < CALL_BOUND_S, f"{getattr(fn, '__name__', fn)} took {elapsed:.1f} s"


def _arrays(dtype: Any, elements: st.SearchStrategy[Any], max_dims: int = 3) -> st.SearchStrategy[Any]:
    return hnp.arrays(
        dtype, hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=12), elements=elements
    )


def _points(n_max: int = 64) -> st.SearchStrategy[Any]:
    return st.integers(0, n_max).flatmap(
        lambda n: st.tuples(
            hnp.arrays(np.float32, (n, 3), elements=WILD32),
            hnp.arrays(np.float32, (n,), elements=st.one_of(st.floats(0, 2, width=32), WILD32)),
        )
    )


# ---- the map --------------------------------------------------------------------------------------


@FUZZ
@given(data=_points(), floor_y=WILD, res=st.sampled_from([0.05, 0.01, 1.0, 1e-6, 1e6]))
# a point on the last column of the 401-cell window (found by CI: the window's edge is inside it)
@example(
    data=(np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]], np.float32), np.zeros(2, np.float32)),
    floor_y=0.0,
    res=0.01,
)
def test_integrate_places_every_accepted_point_in_its_own_cell(
    data: tuple[Any, Any], floor_y: float, res: float
) -> None:
    pts, conf = data
    m = rust_tools.GlobalMap(MAP.replace(resolution_m=res))
    stats = _call(m.integrate, pts, conf, floor_y)
    if stats is None:
        return
    n = len(pts)
    counted = stats.points_ground + stats.points_obstacle + stats.points_ignored + stats.points_out_of_range
    assert counted == n
    # the band points, each in the cell the map itself names for it, or dropped as out of range
    h = pts[:, 1].astype(np.float32) - np.float32(floor_y)
    band = (np.abs(h) <= np.float32(0.10)) | ((h >= np.float32(0.15)) & (h <= np.float32(1.60)))
    inv_r = 1.0 / float(np.float32(res))
    cells = set()
    dropped = 0
    for (x, _, z), b in zip(pts.astype(np.float64), band, strict=True):
        if not b:
            continue
        row, col = round_half_away(z * inv_r), round_half_away(x * inv_r)
        if abs(row) > 2**30 or abs(col) > 2**30:
            dropped += 1
        else:
            cells.add((row, col))
    assert stats.points_out_of_range == dropped
    assert stats.cells_updated == len(cells)
    if cells:
        win_cells = {c for c in cells if abs(c[0]) <= 200 and abs(c[1]) <= 200}  # the 401-cell window
        if win_cells:
            w = m.local_window((0.0, 0.0), size=401)
            count = w.count
            r0, c0 = w.origin_cell
            for row, col in win_cells:
                assert count[row - r0, col - c0] >= 1, (row, col)
            assert int(count.sum()) == len(win_cells), "no cell near the origin got a far point"


def round_half_away(v: float) -> int:
    """Rust's ``f64::round`` (half away from zero), as an exact integer."""
    a = abs(float(v))
    whole = math.floor(a)
    n = whole + (1 if a - whole >= 0.5 else 0)  # the difference is exact for doubles
    return n if v >= 0 else -n


@FUZZ
@given(
    start=st.tuples(WILD, WILD),
    yaw=WILD,
    near=WILD,
    far=WILD,
    half=WILD,
    logodds=WILD32,
)
def test_mark_blocked_motion_is_bounded(
    start: tuple[float, float], yaw: float, near: float, far: float, half: float, logodds: float
) -> None:
    m = rust_tools.GlobalMap(MAP)
    n = _call(m.mark_blocked_motion, start, yaw, near, far, half, logodds)
    if n is not None:
        assert 0 <= n <= 2**20


@FUZZ
@given(xz=st.tuples(WILD, WILD), size=WILD_INT, feats=st.booleans())
def test_windows_and_cells(xz: tuple[float, float], size: int, feats: bool) -> None:
    m = rust_tools.GlobalMap(MAP.replace(feature_dim=2 if feats else 0))
    m.integrate(np.array([[0.0, 0.0, 0.0]], np.float32), np.ones(1, np.float32), 0.0)
    cell = _call(m.world_to_cell, *xz)
    if cell is not None:
        assert all(abs(c) <= 2**30 for c in cell)
        if max(abs(xz[0]), abs(xz[1])) < 1e6:  # the cell's centre is within half a cell
            x, z = m.cell_to_world(*cell)
            assert abs(x - xz[0]) <= 0.025 + 1e-6 and abs(z - xz[1]) <= 0.025 + 1e-6
    # (sizes up to 8192 are valid but allocate a lot: only small ones and refused ones here)
    w = _call(m.local_window, xz, size=size, with_features=feats) if size <= 2000 or size > 8192 else None
    if w is not None:
        assert w.traversability.shape == (size, size)


@FUZZ
@given(
    agent=st.tuples(WILD, WILD),
    yaw=WILD,
    window=st.one_of(st.integers(-2, 300), st.sampled_from([8193, 2**40])),
    iterations=st.one_of(st.integers(0, 8), st.sampled_from([101, 10**9, 2**63])),
    step=st.one_of(st.integers(0, 40), st.sampled_from([2**16 + 1, 2**62])),
    d_safe=WILD,
    horizon=WILD,
)
def test_plan_on_the_map(
    agent: tuple[float, float],
    yaw: float,
    window: int,
    iterations: int,
    step: int,
    d_safe: float,
    horizon: float,
) -> None:
    m = rust_tools.GlobalMap(MAP)
    xs, zs = np.meshgrid(np.arange(-1.0, 1.0, 0.05), np.arange(-1.0, 1.0, 0.05))
    floor = np.stack([xs.ravel(), np.zeros(xs.size), zs.ravel()], 1).astype(np.float32)
    m.integrate(floor, np.ones(len(floor), np.float32), 0.0)
    _call(
        m.plan,
        agent,
        yaw,
        window_cells=window,
        slic_iterations=iterations,
        slic_step_cells=step,
        d_safe_m=d_safe,
        horizon_m=horizon,
    )


@FUZZ
@given(
    n=st.integers(0, 40),
    select=st.booleans(),
    values=st.booleans(),
    disk=st.one_of(st.none(), st.tuples(WILD, WILD, st.integers(0, 400), WILD32)),
    data=st.data(),
)
def test_integrate_pixels(n: int, select: bool, values: bool, disk: Any, data: st.DataObject) -> None:
    pts = data.draw(hnp.arrays(np.float64, (n, 3), elements=WILD))
    conf = data.draw(hnp.arrays(np.float32, (n,), elements=WILD32))
    sel = data.draw(hnp.arrays(np.bool_, (n,))) if select else np.ones(n, bool)
    extra: dict[str, Any] = {}
    if values:
        extra = {
            "values": data.draw(hnp.arrays(np.float32, (n,), elements=WILD32)),
            "value_confidence": data.draw(hnp.arrays(np.float32, (n,), elements=WILD32)),
            "floor": data.draw(hnp.arrays(np.bool_, (n,))),
        }
    m = rust_tools.GlobalMap(MAP)
    _call(m.integrate_pixels, pts, conf, sel, 0.0, floor_disk=disk, **extra)


@FUZZ
@given(
    res=WILD32,
    tile=WILD_INT,
    dim=st.integers(-1, 5000),
    lam=WILD32,
    bands=st.tuples(WILD32, WILD32, WILD32),
)
def test_map_parameters(
    res: float, tile: int, dim: int, lam: float, bands: tuple[float, float, float]
) -> None:
    _call(rust_tools.GlobalMap, res, tile, dim, lam, *bands)


@FUZZ
@given(blob=st.binary(max_size=200), key=st.tuples(WILD_INT, WILD_INT), digest=st.text(max_size=70))
def test_restore_of_arbitrary_bytes_is_refused_cleanly(
    blob: bytes, key: tuple[int, int], digest: str
) -> None:
    m = rust_tools.GlobalMap(MAP)
    with contextlib.suppress(rust_tools.SnapshotError):
        _call(m.restore, [(key, digest, blob)])
    assert m.tile_count in (0, 1)


# ---- planning -------------------------------------------------------------------------------------


@FUZZ
@given(
    trav=_arrays(np.bool_, st.booleans()),
    src=_arrays(np.bool_, st.booleans()),
    res=WILD,
    order=WILD_INT,
    stop=st.one_of(st.none(), st.tuples(WILD_INT, WILD_INT)),
    max_d=st.one_of(st.none(), WILD),
)
def test_fmm_distance(trav: Any, src: Any, res: float, order: int, stop: Any, max_d: Any) -> None:
    out = _call(rust_tools.fmm_distance, trav, src, res, order=order, stop_at=stop, max_distance_m=max_d)
    if out is not None:
        assert out.shape == trav.shape and not np.isnan(out).any()


@FUZZ
@given(
    nav=_arrays(np.bool_, st.booleans()),
    occ=_arrays(np.bool_, st.booleans()),
    cell=st.tuples(WILD_INT, WILD_INT),
    d_safe=WILD,
    res=WILD,
    snap=WILD,
)
def test_safe_region(
    nav: Any, occ: Any, cell: tuple[int, int], d_safe: float, res: float, snap: float
) -> None:
    _call(rust_tools.safe_region, nav, occ, cell, d_safe_m=d_safe, resolution_m=res, snap_radius_m=snap)


@FUZZ
@given(
    region=_arrays(np.bool_, st.booleans()),
    data=st.data(),
    step=WILD_INT,
    iterations=st.one_of(st.integers(-1, 6), st.sampled_from([101, 10**9, 2**64])),
    lambdas=st.tuples(WILD32, WILD32),
    a_min=WILD_INT,
)
def test_semantic_slic(
    region: Any, data: st.DataObject, step: int, iterations: int, lambdas: tuple[float, float], a_min: int
) -> None:
    value = data.draw(hnp.arrays(np.float32, region.shape, elements=WILD32))
    feats = data.draw(
        st.one_of(st.none(), hnp.arrays(np.float32, (*region.shape, 3), elements=WILD32))
        if region.ndim == 2
        else st.none()
    )
    _call(
        lambda r, v: rust_tools.semantic_slic(
            r,
            v,
            _PLAN.replace(
                slic_step_cells=step,
                slic_lambda1=lambdas[0],
                slic_lambda2=lambdas[1],
                slic_iterations=iterations,
                a_min_cells=a_min,
            ),
            feats,
        ),
        region,
        value,
    )


@FUZZ
@given(
    dist=_arrays(np.float32, WILD32),
    start=st.tuples(WILD_INT, WILD_INT),
    horizon=WILD,
    agent=st.tuples(WILD, WILD),
    goal=st.tuples(WILD, WILD),
    yaw=WILD,
    tol=WILD,
)
def test_goal_and_action(
    dist: Any, start: Any, horizon: float, agent: Any, goal: Any, yaw: float, tol: float
) -> None:
    _call(rust_tools.short_term_goal, dist, start, horizon)
    got = _call(rust_tools.discrete_action, agent, yaw, goal, tol)
    if got is not None:
        assert got[0] in ("FORWARD", "TURN_LEFT", "TURN_RIGHT", "STOP")


# ---- geometry -------------------------------------------------------------------------------------


@FUZZ
@given(
    n=st.integers(0, 60),
    data=st.data(),
    iters=st.one_of(st.integers(-1, 200), st.sampled_from([10**6 + 1, 10**12, 2**64])),
    refine=st.one_of(st.integers(-1, 20), st.sampled_from([1001, 10**12])),
    thr=WILD,
    conf=WILD,
)
def test_registration(n: int, data: st.DataObject, iters: int, refine: int, thr: float, conf: float) -> None:
    src = data.draw(hnp.arrays(np.float64, (n, 3), elements=WILD))
    dst = data.draw(hnp.arrays(np.float64, (n, 3), elements=WILD))
    w = data.draw(st.one_of(st.none(), hnp.arrays(np.float64, (n,), elements=WILD)))
    _call(rust_tools.umeyama_sim3, src, dst, w)
    _call(
        rust_tools.ransac_sim3,
        src,
        dst,
        w,
        inlier_threshold_m=thr,
        max_iterations=iters,
        confidence=conf,
        refine_iterations=refine,
        min_inliers=3,
    )


@FUZZ
@given(
    scale=WILD,
    quat=st.tuples(WILD, WILD, WILD, WILD),
    t=st.tuples(WILD, WILD, WILD),
    m=hnp.arrays(np.float64, st.sampled_from([(4, 4), (3, 3), (4,)]), elements=WILD),
)
def test_sim3(scale: float, quat: Any, t: Any, m: Any) -> None:
    s = _call(rust_tools.Sim3, scale, list(quat), list(t))
    if s is not None:
        assert s.scale > 0 and all(math.isfinite(v) for v in s.quat_xyzw)
        _call(s.apply, m)
    _call(rust_tools.Sim3.from_matrix, m)
    _call(rust_tools.Sim3.exp, m.ravel()[:7])


@FUZZ
@given(
    hfov=WILD,
    size=st.tuples(WILD_INT, WILD_INT),
    depth=_arrays(np.float32, WILD32),
)
def test_camera(hfov: float, size: tuple[int, int], depth: Any) -> None:
    cam = _call(rust_tools.PinholeCamera, hfov, *size)
    if cam is None:
        cam = rust_tools.PinholeCamera(90.0, 4, 3)
    _call(cam.backproject, depth)
    _call(cam.project, depth.astype(np.float64))


@FUZZ
@given(pts=_arrays(np.float64, WILD), iters=st.one_of(st.integers(-1, 50), st.sampled_from([2**40])))
def test_ground_plane(pts: Any, iters: int) -> None:
    _call(rust_tools.fit_ground_plane, pts, max_iterations=iters)


@FUZZ
@given(rgb=_arrays(np.uint8, st.integers(0, 255)), stride=WILD_INT, radius=WILD_INT)
def test_dense_descriptor(rgb: Any, stride: int, radius: int) -> None:
    _call(rust_tools.dense_descriptor, rgb, stride, radius)


def test_long_calls_stop_on_ctrl_c(tmp_path: Any) -> None:
    """A SLIC call of about a minute (a 4000 x 4000 window, 100 rounds) stops within seconds of
    SIGINT with KeyboardInterrupt (the GIL is released; the loop polls for signals)."""
    import signal
    import subprocess
    import sys

    script = tmp_path / "slic.py"
    script.write_text(
        "import time, numpy as np, rust_tools\n"
        "region = np.ones((4000, 4000), bool)\n"
        "value = np.random.default_rng(0).random((4000, 4000), dtype=np.float32)\n"
        "print('start', flush=True)\n"
        "t = time.perf_counter()\n"
        "try:\n"
        "    plan = rust_tools.PlanParams(window_cells=1, d_safe_m=0.25, snap_radius_m=0.5,\n"
        "        slic_step_cells=20, slic_lambda1=20.0, slic_lambda2=10.0, slic_iterations=100,\n"
        "        a_min_cells=40, d_wp_m=0.25, d_cyc_pos_m=0.5, d_cyc_wp_m=0.3, hysteresis_margin=0.05,\n"
        "        horizon_m=1.0, turn_tolerance_deg=15.0)\n"
        "    rust_tools.semantic_slic(region, value, plan)\n"
        "    print('finished', time.perf_counter() - t)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', time.perf_counter() - t)\n"
    )
    # a shell that starts the suite in the background (`./.ci/test &`) leaves SIGINT ignored, and an
    # ignored SIGINT is inherited and never becomes KeyboardInterrupt: the child gets the default
    proc = subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "start"
        time.sleep(1.0)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
        waited = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert out.startswith("interrupted"), out
    assert waited < 10.0, f"SIGINT took {waited:.1f} s to stop the call"


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (
            lambda m: m.mark_blocked_motion(
                (0.0, 0.0), 0.0, near_m=0.1, far_m=1e6, half_width_m=1e6, logodds=2.0
            ),
            "cells",
        ),
        (lambda m: m.world_to_cell(1e30, 1e30), "extent"),
        (lambda m: m.local_window((4.7e17, 0.0), 480), "extent"),
        (lambda m: m.plan((1e30, 0.0), 0.0, _PLAN), "extent"),
        (lambda m: m.plan((0.0, 0.0), 0.0, _PLAN.replace(slic_iterations=10**9)), "iterations"),
        (lambda m: _PLAN.replace(window_cells=10**9), "window_cells"),
    ],
)
def test_unbounded_work_is_refused_at_once(call: Callable[[Any], Any], match: str) -> None:
    m = rust_tools.GlobalMap(MAP)
    m.integrate(np.array([[0.0, 0.0, 0.0]], np.float32), np.ones(1, np.float32), 0.0)
    t0 = time.perf_counter()
    with pytest.raises(rust_tools.InvalidValueError, match=match):
        call(m)
    assert time.perf_counter() - t0 < 1.0


def test_far_points_are_counted_not_placed_near_the_origin() -> None:
    m = rust_tools.GlobalMap(MAP)
    pts = np.array([[1e30, 0.0, 1e30], [4.7e17, 0.0, 4.7e17], [0.3, 0.0, -0.2]], np.float32)
    stats = m.integrate(pts, np.ones(3, np.float32), 0.0)
    assert stats.points_out_of_range == 2 and stats.cells_updated == 1
    w = m.local_window((0.0, 0.0), size=101)
    assert int(w.count.sum()) == 1
    row, col = m.world_to_cell(0.3, -0.2)
    r0, c0 = w.origin_cell
    assert w.count[row - r0, col - c0] == 1


def test_the_config_bounds_slic_iterations_where_rust_tools_does() -> None:
    """``mapping.slic_iterations`` is validated to the same cap the planner enforces: every value
    the configuration accepts runs, the first one it refuses is refused by ``rust_tools`` too."""
    from pydantic import ValidationError

    from graph.config import AgentConfig, MappingConfig

    cap = next(m.le for m in MappingConfig.model_fields["slic_iterations"].metadata if hasattr(m, "le"))
    assert AgentConfig.model_validate({"mapping": {"slic_iterations": cap}}).mapping.slic_iterations == cap
    with pytest.raises(ValidationError, match="less than or equal to"):
        AgentConfig.model_validate({"mapping": {"slic_iterations": cap + 1}})
    m = rust_tools.GlobalMap(MAP)
    m.integrate(np.array([[0.0, 0.0, 0.0]], np.float32), np.ones(1, np.float32), 0.0)
    m.plan((0.0, 0.0), 0.0, _PLAN.replace(slic_iterations=cap))
    with pytest.raises(rust_tools.InvalidValueError, match="iterations"):
        m.plan((0.0, 0.0), 0.0, _PLAN.replace(slic_iterations=cap + 1))
