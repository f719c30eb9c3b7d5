"""The DWA's control cycle, compiled with numba (``cache=True``: compiled once per machine,
``robotnav warmup``).

:meth:`robotnav.control.dwa.DWAController.compute` with ``fused=True`` is two kernel calls around
numpy's float32 ``sin`` and ``cos`` (numpy's SIMD versions, which a scalar loop would not
reproduce bit for bit):

* :func:`prepare`: the sampled dynamic window (eqs. 10-11, the wheel and speed limits), each
  candidate's speed, its stob path's scaled twist, and the rollouts' half angles ``h = wz t / 2``
  for the time-based rollout and the stob path stacked in one array, one column per sampled wz
  (the candidates that share a wz share their angles: the sines and cosines of a few columns, not
  of every candidate; numpy's are elementwise, so each value is the one a full array would get);
* :func:`cycle`: everything after the sines and cosines: the rollout positions of
  :func:`robotnav.control.rollout.rollout_xy`, the clearance window of
  :func:`robotnav.control.clearance.build_window` (the crop of the static field, the scan
  endpoints rasterised and their exact Euclidean distance transform, the bilinear coefficients),
  the clearance along every rollout, the gap to the predicted dynamic obstacles, eq. 12, the four
  terms of eq. 13 (and the smooth term), their normalisation and the best candidate.

Each step does the arithmetic of the numpy reference (``DWAController(..., fused=False)``) in the
same precision and order: float32 where it uses float32, numpy's pairwise summation for the
normalising sums, no fastmath (no reassociation, no fused multiply-adds). The one exception is
the wheel speeds of the window (a 3-term dot product BLAS may fuse), which are only compared
against the wheel limit with a 1e-9 relative margin. So the controller picks the same command
either way, with the same scores; tests compare the kernels with their references on
randomised inputs.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel

_SMALL_WZ = 1e-9
_BIG = np.int64(1) << 60  # "no scan point in this column" for the distance transform

# the rows of :func:`cycle`'s float64 output
ROWS = ("dev", "stob", "dyob", "velo", "min_clear", "free_dist", "brake_dist",
        "s_head", "s_stob", "s_dyob", "s_velo", "total", "gap")
(R_DEV, R_STOB, R_DYOB, R_VELO, R_MIN_CLEAR, R_FREE, R_BRAKE, R_S_HEAD, R_S_STOB, R_S_DYOB,
 R_S_VELO, R_TOTAL, R_GAP) = range(len(ROWS))

# the constants of one controller (``constants[i]``), set by DWAController
(C_AX, C_AY, C_ALPHA, C_MAX_WHEEL, C_R_FP, C_STOB_CAP, C_DYOB_CAP, C_LOCAL_RES, C_PERIOD, C_HORIZON,
 C_YAW_WEIGHT, C_GOAL_RADIUS, C_W_HEAD, C_W_STOB, C_W_DYOB, C_W_VELO, C_W_SMOOTH, C_VX_LO, C_VX_HI,
 C_VY_LO, C_VY_HI, C_WZ_LO, C_WZ_HI, C_NVX, C_NVY, C_NWZ, C_MAX_ACC_XY) = range(27)
N_CONSTANTS = 27

# where :func:`cycle`'s ``state`` holds the pose, the goal, the critics' scalars and the field's geometry
S_POSE, S_GOAL, S_SCALARS, S_GEOM = 0, 3, 5, 11
N_STATE = 14


@kernel
def _pmin(a, b):
    """Python's ``min(a, b)``: ``a`` unless ``b < a``."""
    return b if b < a else a


@kernel
def _pmax(a, b):
    """Python's ``max(a, b)``: ``a`` unless ``b > a``."""
    return b if b > a else a


@kernel
def _axis(out, current, step, lo_lim, hi_lim, n):
    """:func:`robotnav.control.dwa._axis` into ``out``; returns the number of samples."""
    lo = _pmax(current - step, lo_lim)
    hi = _pmin(current + step, hi_lim)
    if lo > hi:
        lo = current - step if current > hi_lim else current + step
        hi = lo
    if n == 1 or hi - lo < 1e-12:
        out[0] = _pmin(_pmax(current, lo), hi)
        return 1
    for i in range(n):
        out[i] = lo + (hi - lo) * (i / (n - 1))
    return n


@kernel
def _nudged(wz):
    """wz, or +-1e-9 rad/s where it is smaller (:func:`robotnav.control.rollout.rollout_xy`)."""
    if abs(wz) < _SMALL_WZ:
        return -_SMALL_WZ if wz < 0 else _SMALL_WZ
    return wz


@kernel
def prepare(vel, allowed, cs, kin, holonomic, constants, times, stob_times):
    """The dynamic window and what the rollouts need before their sines and cosines.

    ``vel`` (vx, vy, wz) now; ``allowed``: the translational speed cap (inf: none); ``cs``:
    (cos, sin) of the start yaw; ``kin``: the mecanum inverse matrix (4, 3), or for a differential
    base one row (radius, half track, 0). Returns ``v`` (K, 3) float64, ``speed`` (K,), ``uvw``
    (5, K) float32 (rows 0-3 the map-frame initial velocity of the rollout and of the stob path,
    row 4 ``2 / wz``), ``col`` (K,) each candidate's wz sample and ``h`` (T + Ts, kw) float32, the
    half angles of each wz sample (the rollout's rows, then the stob path's): they depend on wz
    alone, so the sines and cosines are taken of kw columns, not of K (numpy's are elementwise)."""
    c = constants
    n_vx, n_vy, n_wz = int(c[C_NVX]), int(c[C_NVY]), int(c[C_NWZ])
    ax = np.empty(n_vx)
    ay = np.empty(max(n_vy, 1))
    aw = np.empty(n_wz)
    kx = _axis(ax, vel[0], c[C_AX] * c[C_PERIOD], c[C_VX_LO], c[C_VX_HI], n_vx)
    kw = _axis(aw, vel[2], c[C_ALPHA] * c[C_PERIOD], c[C_WZ_LO], c[C_WZ_HI], n_wz)
    if holonomic:
        ky = _axis(ay, vel[1], c[C_AY] * c[C_PERIOD], c[C_VY_LO], c[C_VY_HI], n_vy)
    else:
        ay[0] = 0.0
        ky = 1
    n = kx * ky * kw
    g = np.empty((n, 3))
    gcol = np.empty(n, np.int64)
    wheels = np.empty(n)
    speed = np.empty(n)
    i = 0
    for a in range(kx):
        for b in range(ky):
            for d in range(kw):
                g[i, 0] = ax[a]
                g[i, 1] = ay[b]
                g[i, 2] = aw[d]
                gcol[i] = d
                if holonomic:
                    m = 0.0
                    for r in range(4):
                        w = abs(g[i, 0] * kin[r, 0] + g[i, 1] * kin[r, 1] + g[i, 2] * kin[r, 2])
                        m = w if w > m else m
                else:
                    m = max(abs((g[i, 0] - g[i, 2] * kin[0, 1]) / kin[0, 0]),
                            abs((g[i, 0] + g[i, 2] * kin[0, 1]) / kin[0, 0]))
                wheels[i] = m
                speed[i] = math.hypot(g[i, 0], g[i, 1])
                i += 1
    lim = c[C_MAX_WHEEL] * (1 + 1e-9)
    keep = np.empty(n, np.bool_)
    k = 0
    for i in range(n):
        keep[i] = wheels[i] <= lim and speed[i] <= allowed + 1e-9
        k += keep[i]
    if k == 0:  # nothing within the wheel/speed limits: brake as hard as allowed
        wmin = wheels.min() + 1e-9
        for i in range(n):
            keep[i] = wheels[i] <= wmin
            k += keep[i]
    v = np.empty((k, 3))
    sp = np.empty(k)
    col = np.empty(k, np.int64)
    j = 0
    for i in range(n):
        if keep[i]:
            v[j, 0] = g[i, 0]
            v[j, 1] = g[i, 1]
            v[j, 2] = g[i, 2]
            sp[j] = speed[i]
            col[j] = gcol[i]
            j += 1
    s_ref = sp.max()
    c0, s0 = cs[0], cs[1]
    uvw = np.empty((5, k), np.float32)
    for j in range(k):
        vx, vy, wz = v[j, 0], v[j, 1], v[j, 2]
        scale = s_ref / sp[j] if sp[j] > 1e-9 else 1.0
        vsx, vsy = vx * scale, vy * scale
        uvw[0, j] = np.float32(c0 * vx - s0 * vy)
        uvw[1, j] = np.float32(s0 * vx + c0 * vy)
        uvw[2, j] = np.float32(c0 * vsx - s0 * vsy)
        uvw[3, j] = np.float32(s0 * vsx + c0 * vsy)
        uvw[4, j] = np.float32(2.0 / _nudged(wz))
    t_n, ts_n = times.shape[0], stob_times.shape[0]
    h = np.empty((t_n + ts_n, kw), np.float32)
    for d in range(kw):
        hw = np.float32(0.5 * _nudged(aw[d]))
        for i in range(t_n):
            h[i, d] = times[i] * hw
        for i in range(ts_n):
            h[t_n + i, d] = stob_times[i] * hw
    return v, sp, uvw, col, h


@kernel
def _edt_squared(occ, ny, nx):
    """Squared Euclidean distance (cells, exact integers) from every cell of the (ny, nx) grid to
    the nearest cell with ``occ`` set (at least one is): Felzenszwalb and Huttenlocher's two
    passes, the column distances by two scans, the rows by the lower envelope of parabolas."""
    col = np.empty((ny, nx), np.int64)
    for x in range(nx):
        d = -1
        for y in range(ny):
            if occ[y, x]:
                d = 0
            elif d >= 0:
                d += 1
            col[y, x] = d
        d = -1
        for y in range(ny - 1, -1, -1):
            if occ[y, x]:
                d = 0
            elif d >= 0:
                d += 1
            if d >= 0 and (col[y, x] < 0 or d < col[y, x]):
                col[y, x] = d
    out = np.empty((ny, nx), np.int64)
    v = np.empty(nx, np.int64)
    z = np.empty(nx + 1)
    for y in range(ny):
        k = -1
        for q in range(nx):
            cq = col[y, q]
            if cq < 0:
                continue
            fq = cq * cq + q * q
            while k >= 0:
                p = v[k]
                cp = col[y, p]
                s = (fq - (cp * cp + p * p)) / (2.0 * (q - p))
                if s <= z[k]:
                    k -= 1
                else:
                    break
            if k < 0:
                k = 0
                v[0] = q
                z[0] = -np.inf
            else:
                k += 1
                v[k] = q
                z[k] = s
            z[k + 1] = np.inf
        j = 0
        for q in range(nx):
            while z[j + 1] < q:
                j += 1
            p = v[j]
            cp = col[y, p]
            out[y, q] = (q - p) * (q - p) + cp * cp
    return out


@kernel
def edt(occ):
    """Euclidean distance (cells) to the nearest set cell of ``occ``, as
    ``scipy.ndimage.distance_transform_edt(~occ)`` (the square root of the same exact integer)."""
    ny, nx = occ.shape
    d2 = _edt_squared(occ, ny, nx)
    out = np.empty((ny, nx))
    for y in range(ny):
        for x in range(nx):
            out[y, x] = math.sqrt(np.float64(d2[y, x]))
    return out


@kernel
def window_values(field, has_field, res, ox, oy, points, bounds):
    """:func:`robotnav.control.clearance.build_window`'s values for a field whose origin is not
    rotated (or none, ``has_field`` False, cells of ``res`` from (0, 0)): ``(values (ny, nx)
    float32, x0, y0, ok)``; ``ok`` False when there is neither a field nor a scan point."""
    xmin, ymin, xmax, ymax = bounds[0], bounds[1], bounds[2], bounds[3]
    n_pts = points.shape[0]
    if not has_field and n_pts == 0:
        return np.zeros((1, 1), np.float32), 0.0, 0.0, False
    ix0 = math.floor((xmin - ox) / res - 0.5)
    iy0 = math.floor((ymin - oy) / res - 0.5)
    nx = math.floor((xmax - ox) / res - 0.5) - ix0 + 2
    ny = math.floor((ymax - oy) / res - 0.5) - iy0 + 2
    x0, y0 = ox + (ix0 + 0.5) * res, oy + (iy0 + 0.5) * res
    values = np.zeros((ny, nx), np.float32)
    if has_field:
        h, w = field.shape
        for iy in range(max(iy0, 0), min(iy0 + ny, h)):
            for ix in range(max(ix0, 0), min(ix0 + nx, w)):
                values[iy - iy0, ix - ix0] = np.float32(field[iy, ix])
    have_values = has_field
    if n_pts:
        occ = np.zeros((ny, nx), np.bool_)
        inside = 0
        for i in range(n_pts):
            jx = math.floor((points[i, 0] - x0) / res + 0.5)
            jy = math.floor((points[i, 1] - y0) / res + 0.5)
            if jx >= 0 and jy >= 0 and jx < nx and jy < ny:
                occ[jy, jx] = True
                inside += 1
        if inside:
            d2 = _edt_squared(occ, ny, nx)
            for iy in range(ny):
                for ix in range(nx):
                    d = np.float32(math.sqrt(np.float64(d2[iy, ix])) * res)
                    if not have_values or d < values[iy, ix]:
                        values[iy, ix] = d
            have_values = True
    if not have_values:  # only scan points, all of them outside the window
        fill = np.float32(min(xmax - xmin, ymax - ymin) / 2)
        for iy in range(ny):
            for ix in range(nx):
                values[iy, ix] = fill
    else:  # from the obstacle cell's boundary, not its centre
        half = np.float32(0.5 * res)
        zero = np.float32(0.0)
        for iy in range(ny):
            for ix in range(nx):
                values[iy, ix] = max(values[iy, ix] - half, zero)
    return values, x0, y0, True


@kernel
def coefficients(values):
    """The bilinear coefficients of :class:`robotnav.control.clearance.ClearanceWindow`,
    interleaved: ``coef[iy * nx + ix] = (a, b, c, d)`` (one cache line per lookup)."""
    ny, nx = values.shape
    coef = np.empty((ny * nx, 4), np.float32)
    for iy in range(ny):
        iy1 = min(iy + 1, ny - 1)
        for ix in range(nx):
            ix1 = min(ix + 1, nx - 1)
            v00 = values[iy, ix]
            v01 = values[iy, ix1]
            v10 = values[iy1, ix]
            v11 = values[iy1, ix1]
            i = iy * nx + ix
            coef[i, 0] = v00
            coef[i, 1] = v01 - v00
            coef[i, 2] = v10 - v00
            coef[i, 3] = v00 - v01 - v10 + v11
    return coef


@kernel
def _floor(t):
    """``math.floor`` of a float32 well inside the int64 range, without the library call."""
    i = np.int64(t)  # towards zero
    return i - 1 if t < i else i


@kernel
def _lookup(coef, nx, x0, y0, inv, x, y):
    tx = (x - x0) * inv
    ty = (y - y0) * inv
    ix = _floor(tx)
    iy = _floor(ty)
    tx = tx - np.float32(ix)
    ty = ty - np.float32(iy)
    i = iy * nx + ix
    n = coef.shape[0]
    if i < 0:
        i = 0
    elif i >= n:
        i = n - 1
    vd = coef[i, 3] * tx
    vd = vd + coef[i, 2]
    vd = vd * ty
    return (coef[i, 0] + coef[i, 1] * tx) + vd


@kernel
def _at_point(coef, nx, ny, x0, y0, res):
    """``ClearanceWindow.at_point(0, 0)`` of the window relative to the pose (float64)."""
    fx = min(max((0.0 - x0) / res, 0.0), nx - 1.0)
    fy = min(max((0.0 - y0) / res, 0.0), ny - 1.0)
    ix, iy = min(int(fx), nx - 1), min(int(fy), ny - 1)
    tx, ty = fx - ix, fy - iy
    i = iy * nx + ix
    a, b, c, d = np.float64(coef[i, 0]), np.float64(coef[i, 1]), np.float64(coef[i, 2]), np.float64(coef[i, 3])
    return a + tx * b + ty * (c + tx * d)


@kernel
def _block(a, lo, n):
    """numpy's pairwise summation of a block of at most 128: eight partial sums (fewer than 8
    elements: in order)."""
    if n < 8:
        r = 0.0
        for i in range(n):
            r += a[lo + i]
        return r
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    m = n - n % 8
    while i < m:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@kernel
def pairwise_sum(a):
    """``float(a.sum())`` of a 1-D float64 array, bit for bit: numpy's pairwise summation (blocks
    of at most 128 summed by :func:`_block`, longer runs split in halves, each half's length a
    multiple of 8), its recursion unrolled onto a stack (numba's cache does not keep recursive
    functions safely)."""
    n = a.shape[0]
    if n <= 128:
        return 0.0 + _block(a, 0, n)
    los = np.empty(128, np.int64)
    ns = np.empty(128, np.int64)
    split = np.zeros(128, np.bool_)
    vals = np.empty(128)
    sp, vp = 0, 0
    los[0], ns[0] = 0, n
    while sp >= 0:
        lo, m = los[sp], ns[sp]
        if m <= 128:
            vals[vp] = _block(a, lo, m)
            vp += 1
            sp -= 1
        elif split[sp]:  # both halves summed: combine them
            vals[vp - 2] = vals[vp - 2] + vals[vp - 1]
            vp -= 1
            split[sp] = False
            sp -= 1
        else:
            split[sp] = True
            n2 = m // 2
            n2 -= n2 % 8
            los[sp + 1], ns[sp + 1], split[sp + 1] = lo + n2, m - n2, False
            los[sp + 2], ns[sp + 2], split[sp + 2] = lo, n2, False
            sp += 2
    return 0.0 + vals[0]


@kernel
def _normalise(term, admissible, scratch):
    """:func:`robotnav.control.critics.normalise` into ``term`` (in place)."""
    k = term.shape[0]
    for i in range(k):
        scratch[i] = term[i] if admissible[i] else 0.0
    s = pairwise_sum(scratch)
    for i in range(k):
        term[i] = scratch[i] / s if s > 0 else 0.0


@kernel
def wrap(a):
    """:func:`robotnav.core.types.wrap_angle` of one float64 as its array branch computes it:
    ``remainder(a + pi, 2 pi) - pi`` (numpy's floored remainder), then -pi to pi."""
    b = 2.0 * np.pi
    x = a + np.pi
    m = x if -b < x < b else np.fmod(x, b)  # fmod(x, b) is x itself there
    if m != 0.0:
        if (m < 0) != (b < 0):
            m += b
    else:
        m = 0.0
    w = m - np.pi
    return np.pi if w == -np.pi else w


@kernel
def cycle(v, speed, uvw, col, sh, ch, times, t_prev, constants, state, field, has_field, points, obstacles,
          px, py):
    """One control cycle after the rollouts' sines and cosines (``sh``, ``ch`` of
    :func:`prepare`'s ``h``, one column per wz sample; ``col``: each candidate's). See the module
    docstring; the reference is the numpy branch of :meth:`robotnav.control.dwa.DWAController.compute`.

    ``state`` (float64, :data:`N_STATE`): at :data:`S_POSE` the pose (x, y, yaw); at :data:`S_GOAL`
    the goal (x, y); at :data:`S_SCALARS` (holonomic, arrived, bearing, yaw target, d0, previous
    direction (nan: none)); at :data:`S_GEOM` (resolution, origin x, origin y) of ``field`` (the
    static clearance, float64), or of the scan raster without a field. ``points`` (N, 2) finite
    scan endpoints; ``obstacles`` (M, 5) finite rows; ``px, py`` (T, K) float32 get the rollout
    positions relative to the pose.

    Returns ``(out, flags, near, best, c_start, counts)``: ``out`` (len(ROWS), K) float64 (the rows
    of :data:`ROWS`), ``flags`` (4, K) bool: admissible, static collision, eq. 12 met, and
    statically safe with eq. 12 met (the evasion's candidates); ``near`` (M,) the obstacles within
    reach, ``best`` the largest total among the admissible (-1: none), ``counts`` the admissible
    candidates, static and dynamic collisions, eq. 12 violations and obstacles within reach."""
    c = constants
    pose = state[S_POSE:S_POSE + 3]
    goal = state[S_GOAL:S_GOAL + 2]
    scalars = state[S_SCALARS:S_SCALARS + 6]
    field_geom = state[S_GEOM:S_GEOM + 3]
    t_n, k_n = px.shape
    ts_n = sh.shape[0] - t_n
    r_fp = c[C_R_FP]
    # rollout positions (robotnav.control.rollout.rollout_xy, float32, its order)
    sx = np.empty((ts_n, k_n), np.float32)
    sy = np.empty((ts_n, k_n), np.float32)
    lo_x = lo_y = np.inf
    hi_x = hi_y = -np.inf
    for i in range(t_n + ts_n):
        for k in range(k_n):
            tw = uvw[4, k]
            d = col[k]
            s = sh[i, d]
            big_s = ch[i, d] * s
            big_s = big_s * tw
            big_c = s * s
            big_c = big_c * tw
            if i < t_n:
                ux, uy = uvw[0, k], uvw[1, k]
            else:
                ux, uy = uvw[2, k], uvw[3, k]
            x = big_s * ux - big_c * uy
            y = big_s * uy + big_c * ux
            if i < t_n:
                px[i, k] = x
                py[i, k] = y
            else:
                sx[i - t_n, k] = x
                sy[i - t_n, k] = y
            lo_x = min(lo_x, np.float64(x))
            lo_y = min(lo_y, np.float64(y))
            hi_x = max(hi_x, np.float64(x))
            hi_y = max(hi_y, np.float64(y))
    s_ref = speed.max()
    horizon = c[C_HORIZON]
    reach = s_ref * horizon
    # the clearance window (build_window), relative to the pose
    margin = c[C_STOB_CAP] + r_fp + 2 * c[C_LOCAL_RES]
    bounds = np.empty(4)
    bounds[0] = pose[0] + _pmin(lo_x, 0.0) - margin
    bounds[1] = pose[1] + _pmin(lo_y, 0.0) - margin
    bounds[2] = pose[0] + _pmax(hi_x, 0.0) + margin
    bounds[3] = pose[1] + _pmax(hi_y, 0.0) + margin
    res = field_geom[0]
    values, wx0, wy0, has_window = window_values(field, has_field, res, field_geom[1], field_geom[2],
                                                 points, bounds)
    out = np.empty((13, k_n))
    min_clear, free_dist = out[R_MIN_CLEAR], out[R_FREE]
    flags = np.zeros((4, k_n), np.bool_)
    admissible, static_hit, eq12_ok, evade = flags[0], flags[1], flags[2], flags[3]
    if has_window:
        ny, nx = values.shape
        coef = coefficients(values)
        x0r, y0r = wx0 - pose[0], wy0 - pose[1]
        c_start = _at_point(coef, nx, ny, x0r, y0r, res)
        threshold = np.float32(min(r_fp, c_start) if c_start <= r_fp else r_fp)
        fx0, fy0, inv = np.float32(x0r), np.float32(y0r), np.float32(1.0 / res)
        mc = np.empty(k_n, np.float32)
        first = np.empty(k_n, np.int64)
        end_clear = np.empty(k_n, np.float32)
        for k in range(k_n):
            mc[k] = np.inf
            first[k] = t_n
        for i in range(t_n):
            for k in range(k_n):
                val = _lookup(coef, nx, fx0, fy0, inv, px[i, k], py[i, k])
                mc[k] = min(mc[k], val)
                if val <= threshold and first[k] == t_n:
                    first[k] = i
                if i == t_n - 1:
                    end_clear[k] = val
        for i in range(ts_n):
            for k in range(k_n):
                val = _lookup(coef, nx, fx0, fy0, inv, sx[i, k], sy[i, k])
                mc[k] = min(mc[k], val)
        cap = c[C_STOB_CAP]
        for k in range(k_n):
            min_clear[k] = mc[k]
            hit = first[k] < t_n
            static_hit[k] = hit
            end_margin = min(max(np.float64(end_clear[k]) - r_fp, 0.0), cap)
            free_dist[k] = speed[k] * t_prev[first[k]] + (0.0 if hit else end_margin)
    else:
        c_start = np.inf
        for k in range(k_n):
            min_clear[k] = np.inf
            free_dist[k] = np.inf
    # eq. 12
    brake = out[R_BRAKE]
    for k in range(k_n):
        t_stop = max(max(abs(v[k, 0]) / c[C_AX], abs(v[k, 1]) / c[C_AY]), abs(v[k, 2]) / c[C_ALPHA])
        brake[k] = speed[k] * (c[C_PERIOD] + 0.5 * t_stop)
        eq12_ok[k] = brake[k] <= free_dist[k] + 1e-9
    # dynamic obstacles within reach, their gap over the horizon
    m_n = obstacles.shape[0]
    near = np.zeros(m_n, np.bool_)
    rel = np.empty((m_n, 5), np.float32)
    n_near = 0
    for m in range(m_n):
        ox0 = np.float32(obstacles[m, 0] - pose[0])
        oy0 = np.float32(obstacles[m, 1] - pose[1])
        ovx = np.float32(obstacles[m, 2])
        ovy = np.float32(obstacles[m, 3])
        dmin = np.float32(np.inf)
        for i in range(t_n):
            t = times[i]
            dmin = min(dmin, np.float32(math.hypot(ox0 + ovx * t, oy0 + ovy * t)))  # (float32 already)
        if np.float64(dmin) - obstacles[m, 4] <= reach + r_fp + c[C_DYOB_CAP]:
            near[m] = True
            rel[n_near, 0] = ox0
            rel[n_near, 1] = oy0
            rel[n_near, 2] = ovx
            rel[n_near, 3] = ovy
            rel[n_near, 4] = np.float32(obstacles[m, 4])
            n_near += 1
    gap = out[R_GAP]
    if n_near:
        g32 = np.empty(k_n, np.float32)
        d2 = np.empty(k_n, np.float32)
        for k in range(k_n):
            g32[k] = np.inf
        for m in range(n_near):
            for k in range(k_n):
                d2[k] = np.inf
            for i in range(t_n):
                t = times[i]
                ox = rel[m, 0] + rel[m, 2] * t
                oy = rel[m, 1] + rel[m, 3] * t
                for k in range(k_n):
                    dx = px[i, k] - ox
                    dy = py[i, k] - oy
                    dx = dx * dx
                    dy = dy * dy
                    dx = dx + dy
                    if dx < d2[k]:
                        d2[k] = dx
            r = rel[m, 4]
            for k in range(k_n):
                g = np.float32(math.sqrt(d2[k])) - r
                if g < g32[k]:
                    g32[k] = g
        fp32 = np.float32(r_fp)
        for k in range(k_n):
            gap[k] = g32[k] - fp32
    else:
        for k in range(k_n):
            gap[k] = np.inf
    counts = np.zeros(5, np.int64)  # admissible, static and dynamic collisions, eq. 12 violations, near
    counts[4] = n_near
    for k in range(k_n):
        admissible[k] = not static_hit[k] and not gap[k] <= 0.0 and eq12_ok[k]
        counts[0] += admissible[k]
        counts[1] += static_hit[k]
        counts[2] += gap[k] <= 0.0
        counts[3] += not eq12_ok[k] and not static_hit[k]
        evade[k] = not static_hit[k] and eq12_ok[k]
    # evaluation, eqs. 13-17 (robotnav.control.critics)
    holonomic, arrived, bearing, target = scalars[0] != 0.0, scalars[1] != 0.0, scalars[2], scalars[3]
    d0, previous = scalars[4], scalars[5]
    gx, gy = goal[0], goal[1]
    yw = c[C_YAW_WEIGHT]
    dev, stob, dyob, velo = out[R_DEV], out[R_STOB], out[R_DYOB], out[R_VELO]
    s_head, s_stob, s_dyob, s_velo = out[R_S_HEAD], out[R_S_STOB], out[R_S_DYOB], out[R_S_VELO]
    total = out[R_TOTAL]
    smooth = np.empty(k_n)
    for k in range(k_n):
        end_x = pose[0] + np.float64(px[t_n - 1, k])
        end_y = pose[1] + np.float64(py[t_n - 1, k])
        end_yaw = pose[2] + v[k, 2] * horizon
        d_end = math.hypot(gx - end_x, gy - end_y)
        ends_at_goal = d_end <= c[C_GOAL_RADIUS]
        if holonomic:
            cx, cy = end_x - pose[0], end_y - pose[1]
            if arrived:
                e = 0.0 if ends_at_goal else 0.5 * math.pi
            elif math.hypot(cx, cy) > 1e-6:
                e = abs(wrap(bearing - math.atan2(cy, cx)))
            else:
                e = 0.5 * math.pi
            if yw > 0:
                e = (1.0 - yw) * e + yw * abs(wrap(target - end_yaw))
        else:
            e = 0.0 if ends_at_goal else abs(wrap(math.atan2(gy - end_y, gx - end_x) - end_yaw))
        dev[k] = e
        s_head[k] = math.pi - e
        stob[k] = min(max(min_clear[k] - r_fp, 0.0), c[C_STOB_CAP])
        dyob[k] = min(max(gap[k], 0.0), c[C_DYOB_CAP])
        velo[k] = max(d0 - d_end, 0.0) / horizon
        s_stob[k] = stob[k]
        s_dyob[k] = dyob[k]
        s_velo[k] = velo[k]
        if c[C_W_SMOOTH] > 0:
            chx, chy = end_x - pose[0], end_y - pose[1]
            if math.isnan(previous):
                smooth[k] = 0.5 * math.pi
            else:
                e = abs(wrap(math.atan2(chy, chx) - previous)) if math.hypot(chx, chy) > 1e-6 else 0.5 * math.pi
                smooth[k] = math.pi - e
    scratch = np.empty(k_n)
    _normalise(s_head, admissible, scratch)
    _normalise(s_stob, admissible, scratch)
    _normalise(s_dyob, admissible, scratch)
    _normalise(s_velo, admissible, scratch)
    if c[C_W_SMOOTH] > 0:
        _normalise(smooth, admissible, scratch)
    best = -1
    for k in range(k_n):
        s_head[k] = c[C_W_HEAD] * s_head[k]
        s_stob[k] = c[C_W_STOB] * s_stob[k]
        s_dyob[k] = c[C_W_DYOB] * s_dyob[k]
        s_velo[k] = c[C_W_VELO] * s_velo[k]
        tot = s_head[k] + s_stob[k] + s_dyob[k] + s_velo[k]
        if c[C_W_SMOOTH] > 0:
            tot = tot + c[C_W_SMOOTH] * smooth[k]
        if admissible[k]:
            total[k] = tot
            if best < 0 or tot > total[best]:
                best = k
        else:
            total[k] = -np.inf
    return out, flags, near, best, c_start, counts


def warm_up() -> None:
    """Compile (first run on a machine) or load (cached) the kernels, for the argument types the
    controller passes (a map's clearance field is read-only, a costmap's may not be)."""
    from robotnav.control.dwa import DWAController  # the controller warms through its own path
    from robotnav.control.kinematics import MecanumKinematics
    from robotnav.control.params import DWAParams
    from robotnav.core.types import Pose2D, Twist2D
    from robotnav.maps.grid import DistanceField

    class _Limits:
        max_vx_mps, min_vx_mps, max_vy_mps, max_wz_radps = 0.5, -0.2, 0.4, 1.5
        max_ax_mps2, max_ay_mps2, max_alpha_radps2, max_wheel_speed_radps = 1.0, 1.0, 3.0, 30.0

    params = DWAParams(samples_vx=2, samples_vy=2, samples_wz=2, epsilon_smooth=0.1)
    ctl = DWAController(params, _Limits(), MecanumKinematics(0.05, 0.1, 0.1), 0.18, 0.05)
    for writable in (False, True):
        vals = np.full((20, 20), 1.0)
        vals.setflags(write=writable)
        field = DistanceField(vals, 0.05, Pose2D(0.0, 0.0, 0.0))
        for pts, obs in ((None, ()), (np.array([[0.6, 0.5]]), np.array([[0.3, 0.5, 0.1, 0.0, 0.2]]))):
            ctl.compute(Pose2D(0.5, 0.5, 0.0), Twist2D(0.1, 0.0, 0.0), (0.8, 0.5), static_field=field,
                        scan_points_xy=pts, dynamic_obstacles=obs, speed_limit_mps=0.3)
    ctl.compute(Pose2D(0.5, 0.5, 0.0), Twist2D(), (0.8, 0.5), scan_points_xy=np.array([[0.6, 0.5]]))
    occ = np.zeros((3, 3), np.bool_)
    occ[1, 1] = True
    edt(occ)
    pairwise_sum(np.zeros(3))
