"""Global localisation: where on a known map is a robot whose pose is unknown?

A correlative search first: every scan endpoint is scored against the map's likelihood field for
every candidate pose at once, positions on a lattice (``step_m``) over the free space (clearance
above ``min_clearance_m``) and every ``yaw_step_rad``. Each point's cost tolerates the lattice's
half step and the yaw step's arc at its range (a point of a pose between the lattice's nodes still
scores), so the coarse optimum is near the true one. The best distinct candidates are refined by
the localiser's Gauss–Newton matcher (:class:`robotnav.localization.scanmatch.ScanMatcher`), once
from the candidate and once after a fine search over the lattice's cell (``refine_*``), the better
kept: from a node 10 cm off, Gauss–Newton alone can settle with the points inside a thin wall.

Then hypotheses are tracked: each is carried by the odometry (rotating in place is enough: the
robot need not drive) and re-matched on every scan. Each scan scores each hypothesis twice:

- how close its endpoints lie to the map's surfaces (1 = on them), and
- negative evidence (:mod:`robotnav.localization.beam_check`): the fraction of its beams, all of
  them, that contradict the map: that pass through a wall the map has, or stop where the map is
  free. A wrong place in a maze has endpoints near *some* wall, but not beams that stop at the
  first one.

Its fit is their product's mean over the scans. Hypotheses that fit clearly worse than the best
are dropped. A rival within ``ambiguity_margin`` of the best is a tie unless, paired scan by scan
over at least ``paired_min_scans`` scans, it fits worse by ``paired_min_margin`` or has
``paired_min_contradicted`` more of its beams contradicting the map, consistently
(``paired_t`` standard errors): accumulated scans, a likelihood-ratio in spirit, decide where no
single scan does. A feature thinner than a beam (a corner one beam grazes now and then) is not
consistent, and does not decide. The status stays ``localising`` until one hypothesis has beaten
every close rival, fits at least ``min_fit``, its beams contradict the map at most
``max_contradicted`` of the time, and ``min_scans`` scans have passed; ``ambiguous`` (with the
rival poses) when none has after ``max_scans`` — a symmetric room is an answer, not a wrong pose;
``failed`` when none fits. Hand a ``converged`` pose to the EKF with ``Localizer.reset(pose, t)``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.localization.beam_check import BeamCheck
from robotnav.localization.params import GlobalLocParams, ScanMatchParams
from robotnav.localization.scanmatch import ScanMatcher
from robotnav.maps.grid import OccupancyGrid


@dataclasses.dataclass(frozen=True)
class GlobalStatus:
    state: str                     # localising, converged, ambiguous, failed
    pose: Pose2D | None            # the best hypothesis (None before the first scan)
    fit: float                     # its mean fit (1 = every point on a surface, no beam contradicts the map)
    rivals: tuple[Pose2D, ...]     # the other hypotheses still alive
    scans: int

    @property
    def converged(self) -> bool:
        return self.state == "converged"


class _Hyp:
    __slots__ = ("pose", "fits", "bad")

    def __init__(self, pose: Pose2D, fit: float, bad: float) -> None:
        self.pose = pose
        self.fits = [fit]   # per scan (the last max_scans)
        self.bad = [bad]    # per scan: the fraction of its beams that contradict the map

    @property
    def fit(self) -> float:
        return float(np.mean(self.fits))

    @property
    def contradicted(self) -> float:
        return float(np.mean(self.bad))


class GlobalLocalizer:
    def __init__(self, grid: OccupancyGrid, params: GlobalLocParams | None = None,
                 match: ScanMatchParams | None = None) -> None:
        self.p = p = params or GlobalLocParams()
        self.grid = grid
        match = match or ScanMatchParams()
        self.matcher = ScanMatcher(grid, match)
        # the refinement's fine search over the lattice's cell
        self.refiner = ScanMatcher(grid, dataclasses.replace(
            match, search_xy_m=max(p.refine_xy_m, 1e-3), search_step_m=p.refine_step_m,
            search_yaw_rad=max(p.refine_yaw_rad, 1e-3), search_step_rad=p.refine_step_rad,
            search_points=max(match.search_points, 90)))
        self.beams = BeamCheck(grid, p.beam_tol_m, p.beam_tol_rel)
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
    def search(self, points_base: np.ndarray, sensor_base=(0.0, 0.0)) -> list[tuple[Pose2D, float, float]]:
        """Refined distinct candidates for one scan, best first: (pose, fit, fraction of its beams
        contradicting the map)."""
        p, g = self.p, self.grid
        all_pts = pts = np.asarray(points_base, dtype=float).reshape(-1, 2)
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
        beams = self._beams(all_pts, sensor_base)
        out = []
        for prior in picked:
            best: tuple[Pose2D, float, float] = (prior, 0.0, 1.0)
            for res in (self.matcher.match(all_pts, prior, 0.15, 0.1),
                        self.refiner.match(all_pts, prior, 1.0, 1.0)):   # a prior this loose: search
                if res.ok:
                    fit, bad = self.score(all_pts, res.pose, beams)
                    if fit > best[1]:
                        best = (res.pose, fit, bad)
            out.append(best)
        out.sort(key=lambda t: -t[1])
        return out

    def fit(self, points_base: np.ndarray, pose: Pose2D, sensor_base=(0.0, 0.0)) -> float:
        """The scan's fit at ``pose``: see :meth:`score`."""
        pts = np.asarray(points_base, dtype=float).reshape(-1, 2)
        return self.score(pts, pose, self._beams(pts, sensor_base))[0]

    def score(self, points_base: np.ndarray, pose: Pose2D, beams) -> tuple[float, float]:
        """(fit, contradicted) of a scan at ``pose``. ``contradicted``: the fraction of the beams
        that could be checked that pass through an occupied cell or stop where the map is free
        (:class:`robotnav.localization.beam_check.BeamCheck`). ``fit``: the mean over the points
        of exp(-(d / fit_sigma)^2 / 2), d their distance to the map's surface (0 for a point off
        the map), times the fraction of beams that do not contradict it: 1 for a perfect fit."""
        f = self.matcher.field
        q = f.origin_inv.compose(pose).transform_points(points_base)
        if len(q) == 0:
            return 0.0, 1.0
        r, _, _, inside = f.lookup(q[:, 0], q[:, 1])
        z = r / self.p.fit_sigma_m
        near = float(np.mean(np.where(inside, np.exp(-0.5 * z * z), 0.0)))
        ranges, angles, sensor = beams
        bad, checked = self.beams.contradicted(ranges, angles, pose.compose(sensor))
        frac = bad / checked if checked else 1.0
        return near * (1.0 - frac), frac

    @staticmethod
    def _beams(points_base: np.ndarray, sensor_base) -> tuple[np.ndarray, np.ndarray, Pose2D]:
        """The scan as beams from the sensor (at ``sensor_base`` in base_link): ranges, angles
        (base_link's axes) and the sensor's offset as a pose."""
        sx, sy = float(sensor_base[0]), float(sensor_base[1])
        v = points_base - np.array([sx, sy])
        return np.hypot(v[:, 0], v[:, 1]), np.arctan2(v[:, 1], v[:, 0]), Pose2D(sx, sy, 0.0)

    # tracking over scans -------------------------------------------------------------------------
    def update(self, points_base: np.ndarray, odom_pose: Pose2D, sensor_base=(0.0, 0.0)) -> GlobalStatus:
        """One scan's endpoints (base_link), the odometry pose at its time (any frame) and where
        the lidar sits in base_link (the beams start there)."""
        p = self.p
        pts = np.asarray(points_base, dtype=float).reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        self.scans += 1
        if not self._hyps:
            self._hyps = [_Hyp(pose, fit, bad) for pose, fit, bad in self.search(pts, sensor_base) if fit > 0.0]
        else:
            d = self._last_odom.inverse().compose(odom_pose) if self._last_odom is not None else Pose2D()
            beams = self._beams(pts, sensor_base)
            for hyp in self._hyps:
                res = self.matcher.match(pts, hyp.pose.compose(d), 0.05, 0.05)
                hyp.pose = res.pose if res.ok else hyp.pose.compose(d)
                fit, bad = self.score(pts, hyp.pose, beams) if res.ok else (0.0, 1.0)
                hyp.fits.append(fit)
                hyp.bad.append(bad)
                del hyp.fits[:-p.max_scans], hyp.bad[:-p.max_scans]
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
        """Does ``best`` beat ``rival`` (a close one) on the accumulated scans? Paired scan by
        scan, it fits better by a margin, or fewer of its beams contradict the map by a margin,
        in either case consistently: the mean difference well beyond the scans' spread (paired t
        statistic). A difference that shows in a scan now and then (a corner one beam grazes) or
        in one scan only (noise) does not decide."""
        p = self.p
        return (_consistent(_paired(best.fits, rival.fits), p.paired_min_scans, p.paired_min_margin, p.paired_t)
                or _consistent(_paired(rival.bad, best.bad), p.paired_min_scans, p.paired_min_contradicted,
                               p.paired_t))

    def status(self) -> GlobalStatus:
        p = self.p
        if not self._hyps:
            state = "failed" if self.scans else "localising"
            return GlobalStatus(state, None, 0.0, (), self.scans)
        hyps = sorted(self._hyps, key=lambda h: -h.fit)
        close = [h for h in hyps if h.fit >= hyps[0].fit - p.ambiguity_margin]
        # the one hypothesis that beats every close rival, and is beaten by none of them
        winners = [h for h in close if all(self._beaten(h, g) and not self._beaten(g, h)
                                           for g in close if g is not h)]
        best = winners[0] if len(winners) == 1 else hyps[0]
        n = len(best.fits)
        good = best.fit >= p.min_fit and best.contradicted <= p.max_contradicted
        if len(winners) == 1 and good and n >= p.min_scans:
            state = "converged"
        elif n >= p.max_scans or self.scans >= p.max_scans:
            state = "ambiguous" if good else "failed"
        else:
            state = "localising"
        return GlobalStatus(state, best.pose, best.fit, tuple(h.pose for h in hyps if h is not best), self.scans)


def _paired(a: list[float], b: list[float]) -> np.ndarray:
    """Scan-by-scan differences a - b over the scans both have (their last ones)."""
    n = min(len(a), len(b))
    return np.asarray(a[-n:]) - np.asarray(b[-n:]) if n else np.zeros(0)


def _consistent(d: np.ndarray, min_n: int, min_mean: float, t: float) -> bool:
    """The paired differences ``d`` are positive by ``min_mean`` on average, at ``t`` standard
    errors, over ``min_n`` scans at least."""
    if len(d) < min_n:
        return False
    mean = float(d.mean())
    se = float(d.std(ddof=1)) / math.sqrt(len(d))
    return mean >= min_mean and mean > t * max(se, 1e-9)


def _same(a: Pose2D, b: Pose2D, dist_m: float, yaw_rad: float) -> bool:
    return (math.hypot(a.x - b.x, a.y - b.y) < dist_m
            and abs(math.remainder(a.yaw - b.yaw, 2 * math.pi)) < yaw_rad)
