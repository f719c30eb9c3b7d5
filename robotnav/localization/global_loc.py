"""Global localisation: where on a known map is a robot whose pose is unknown?

A correlative search first: every scan endpoint is scored against the map's likelihood field for
every candidate pose at once, positions on a lattice (``step_m``) over the free space (clearance
above ``min_clearance_m``) and every ``yaw_step_rad``. Each point's cost tolerates the lattice's
half step and the yaw step's arc at its range (a point of a pose between the lattice's nodes still
scores), so the coarse optimum is near the true one. The best distinct candidates are refined by
the localiser's Gauss–Newton matcher (:class:`robotnav.localization.scanmatch.ScanMatcher`).

Then hypotheses are tracked: each is carried by the odometry (rotating in place is enough: the
robot need not drive) and re-matched on every scan; its fit is the mean over the scans of
how close its points lie to the map's surfaces (1 = on them). Hypotheses that fit clearly worse than the best are dropped. The status stays
``localising`` until the best has fitted well for ``min_scans`` scans and no other hypothesis fits
within ``ambiguity_margin``; ``ambiguous`` (with the rival poses) when two still fit equally after
``max_scans`` — a symmetric room is an answer, not a wrong pose; ``failed`` when none fits.
Hand a ``converged`` pose to the EKF with ``Localizer.reset(pose, t)``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.localization.params import GlobalLocParams, ScanMatchParams
from robotnav.localization.scanmatch import ScanMatcher
from robotnav.maps.grid import OccupancyGrid


@dataclasses.dataclass(frozen=True)
class GlobalStatus:
    state: str                     # localising, converged, ambiguous, failed
    pose: Pose2D | None            # the best hypothesis (None before the first scan)
    fit: float                     # its mean fit (1 = every point on a surface)
    rivals: tuple[Pose2D, ...]     # the other hypotheses still alive
    scans: int

    @property
    def converged(self) -> bool:
        return self.state == "converged"


class _Hyp:
    __slots__ = ("pose", "fits")

    def __init__(self, pose: Pose2D, fit: float) -> None:
        self.pose = pose
        self.fits = [fit]

    @property
    def fit(self) -> float:
        return float(np.mean(self.fits))


class GlobalLocalizer:
    def __init__(self, grid: OccupancyGrid, params: GlobalLocParams | None = None,
                 match: ScanMatchParams | None = None) -> None:
        self.p = p = params or GlobalLocParams()
        self.grid = grid
        self.matcher = ScanMatcher(grid, match or ScanMatchParams())
        dist = grid.distance.values
        stride = max(int(round(p.step_m / grid.resolution)), 1)
        iy, ix = np.mgrid[stride // 2:grid.shape[0]:stride, stride // 2:grid.shape[1]:stride]
        ok = dist[iy, ix] > p.min_clearance_m
        self.candidates = grid.cell_to_world(ix[ok], iy[ok]).reshape(-1, 2)  # (P, 2) map frame
        # nearest-cell cost lookups on the clearance field, in the map frame
        self._dist = np.asarray(dist, dtype=float)
        self._hyps: list[_Hyp] = []
        self._last_odom: Pose2D | None = None
        self.scans = 0

    # the coarse search -------------------------------------------------------------------------
    def search(self, points_base: np.ndarray) -> list[tuple[Pose2D, float]]:
        """Refined distinct candidates for one scan, best first: (pose, inlier fraction)."""
        p, g = self.p, self.grid
        pts = np.asarray(points_base, dtype=float).reshape(-1, 2)
        r = np.hypot(pts[:, 0], pts[:, 1])
        pts, r = pts[r <= p.max_range_m], r[r <= p.max_range_m]
        if len(pts) < 10 or len(self.candidates) == 0:
            return []
        sel = np.linspace(0, len(pts) - 1, min(p.search_points, len(pts))).round().astype(np.intp)
        sub, rs = pts[sel], r[sel]
        tol = 0.5 * p.step_m * math.sqrt(2.0) + 0.5 * p.yaw_step_rad * rs      # (M,)
        cap = p.cost_cap_m ** 2
        yaws = np.arange(-math.pi, math.pi, p.yaw_step_rad)
        cand = self.candidates
        o = g.origin
        inv = 1.0 / g.resolution
        h, w = self._dist.shape
        costs = np.empty((len(yaws), len(cand)))
        for k, th in enumerate(yaws):   # one yaw at a time keeps the (P, M) arrays small
            c, s = math.cos(th), math.sin(th)
            qx = cand[:, 0:1] + (c * sub[:, 0] - s * sub[:, 1])[None, :]
            qy = cand[:, 1:2] + (s * sub[:, 0] + c * sub[:, 1])[None, :]
            ix = np.floor((qx - o.x) * inv).astype(np.intp)
            iy = np.floor((qy - o.y) * inv).astype(np.intp)
            inside = (ix >= 0) & (iy >= 0) & (ix < w) & (iy < h)
            d = self._dist[np.clip(iy, 0, h - 1), np.clip(ix, 0, w - 1)]
            e = np.maximum(d - tol[None, :], 0.0)
            costs[k] = np.where(inside, np.minimum(e * e, cap), cap).sum(axis=1)
        order = np.argsort(costs, axis=None)
        picked: list[Pose2D] = []
        for flat in order[: 50 * p.hypotheses]:
            k, j = divmod(int(flat), len(cand))
            pose = Pose2D(float(cand[j, 0]), float(cand[j, 1]), float(yaws[k]))
            if all(not _same(pose, q, p.distinct_m, p.distinct_rad) for q in picked):
                picked.append(pose)
                if len(picked) >= p.hypotheses:
                    break
        out = []
        for prior in picked:
            res = self.matcher.match(pts, prior, 0.15, 0.1)
            out.append((res.pose, self.fit(pts, res.pose) if res.ok else 0.0))
        out.sort(key=lambda t: -t[1])
        return out

    def fit(self, points_base: np.ndarray, pose: Pose2D) -> float:
        """Mean over the points of exp(-(d / fit_sigma)^2 / 2), d their distance to the map's
        surface at ``pose`` (0 for a point off the map): 1 for a perfect fit."""
        f = self.matcher.field
        local = f.origin_inv.compose(pose)
        q = local.transform_points(np.asarray(points_base, dtype=float).reshape(-1, 2))
        r, _, _, inside = f.lookup(q[:, 0], q[:, 1])
        if len(q) == 0:
            return 0.0
        z = r / self.p.fit_sigma_m
        near = float(np.mean(np.where(inside, np.exp(-0.5 * z * z), 0.0)))
        return near * (1.0 - self._through_walls(points_base, pose))

    def _through_walls(self, points_base: np.ndarray, pose: Pose2D) -> float:
        """Fraction of beams (a sample of them) that pass through an occupied cell on their way:
        in a dense map (a maze) the endpoints of a wrong pose still lie near some wall, but its
        beams cross walls that the true pose's beams do not."""
        g = self.grid
        pts = np.asarray(points_base, dtype=float).reshape(-1, 2)
        pts = pts[np.linspace(0, len(pts) - 1, min(self.p.ray_check_beams, len(pts))).round().astype(np.intp)]
        r = np.hypot(pts[:, 0], pts[:, 1])
        stop = r - self.p.ray_check_margin_m
        step = g.resolution
        n = np.maximum(np.floor(stop / step).astype(np.intp), 0)
        if n.sum() == 0:
            return 0.0
        beam = np.repeat(np.arange(len(pts)), n)
        k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n) + 1
        t = k * step / np.maximum(r[beam], 1e-9)
        q = pose.transform_points(pts[beam] * t[:, None])
        ix, iy = g.world_to_cell(q)
        inside = g.in_bounds(ix, iy)
        occ = np.where(inside, g.occupied[np.clip(iy, 0, g.shape[0] - 1), np.clip(ix, 0, g.shape[1] - 1)], True)
        crossed = np.zeros(len(pts), dtype=bool)
        crossed[beam[occ]] = True
        return float(crossed.mean())

    # tracking over scans -------------------------------------------------------------------------
    def update(self, points_base: np.ndarray, odom_pose: Pose2D) -> GlobalStatus:
        """One scan (base frame) and the odometry pose at its time (any frame)."""
        p = self.p
        pts = np.asarray(points_base, dtype=float).reshape(-1, 2)
        self.scans += 1
        if not self._hyps:
            self._hyps = [_Hyp(pose, fit) for pose, fit in self.search(pts) if fit > 0.0]
        else:
            d = self._last_odom.inverse().compose(odom_pose) if self._last_odom is not None else Pose2D()
            for hyp in self._hyps:
                res = self.matcher.match(pts, hyp.pose.compose(d), 0.05, 0.05)
                hyp.pose = res.pose if res.ok else hyp.pose.compose(d)
                hyp.fits.append(self.fit(pts, hyp.pose) if res.ok else 0.0)
                del hyp.fits[:-p.max_scans]
            self._merge()
        self._last_odom = odom_pose
        return self.status()

    def _merge(self) -> None:
        p = self.p
        hyps = sorted(self._hyps, key=lambda h: -h.fit)
        kept: list[_Hyp] = []
        for hyp in hyps:
            if hyps and hyp.fit < hyps[0].fit - p.prune_margin:
                continue
            if any(_same(hyp.pose, q.pose, 0.1, 0.1) for q in kept):
                continue
            kept.append(hyp)
        self._hyps = kept

    def _beaten(self, best: _Hyp, rival: _Hyp) -> bool:
        """A rival that fits worse than the best scan after scan, by a margin well beyond the
        scans' spread (paired t statistic), is not a tie: the small difference is consistent."""
        p = self.p
        d = _paired(best, rival)
        if len(d) < p.paired_min_scans:
            return False
        mean = float(d.mean())
        se = float(d.std(ddof=1)) / math.sqrt(len(d))
        return mean >= p.paired_min_margin and mean > p.paired_t * max(se, 1e-9)

    def status(self) -> GlobalStatus:
        p = self.p
        if not self._hyps:
            state = "failed" if self.scans else "localising"
            return GlobalStatus(state, None, 0.0, (), self.scans)
        hyps = sorted(self._hyps, key=lambda h: -h.fit)
        best = hyps[0]
        rivals = [h for h in hyps[1:] if h.fit >= best.fit - p.ambiguity_margin
                  and not self._beaten(best, h)]
        n = len(best.fits)
        if best.fit >= p.min_fit and not rivals and n >= p.min_scans:
            state = "converged"
        elif n >= p.max_scans or self.scans >= p.max_scans:
            state = "ambiguous" if best.fit >= p.min_fit else "failed"
        else:
            state = "localising"
        return GlobalStatus(state, best.pose, best.fit, tuple(h.pose for h in hyps[1:]), self.scans)


def _paired(a: _Hyp, b: _Hyp) -> np.ndarray:
    n = min(len(a.fits), len(b.fits))
    return np.asarray(a.fits[-n:]) - np.asarray(b.fits[-n:]) if n else np.zeros(0)


def _same(a: Pose2D, b: Pose2D, dist_m: float, yaw_rad: float) -> bool:
    return (math.hypot(a.x - b.x, a.y - b.y) < dist_m
            and abs(math.remainder(a.yaw - b.yaw, 2 * math.pi)) < yaw_rad)
