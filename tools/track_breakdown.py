"""Where the tracker's velocity error comes from, on a simulated scenario (issue 15).

``capture``: one closed-loop ``robotnav sim`` run, keeping perception's inputs (each scan with
the pose and twist it was processed with, and the cycle that processed it) and the truth of every
cycle (all moving obstacles, which of them the recorder counts as visible, the robot's position).
``replay``: those inputs through a fresh :class:`Perception` with any parameters (open loop, so two
trackers see identical scans), scored exactly as ``robotnav sim`` scores (:func:`score_tracks`),
and each matched velocity sample put down to one cause:

* ``no_info``: the obstacle's velocity jumped (a walker turned round) and no scan processed so far
  measured it after the jump: no causal filter can know of it; error ~ the jump (2 v);
* ``reacquire``: within ``settle_s`` of such a jump, after that first measurement;
* ``birth``: the track is younger than 1 s (its velocity starts unknown);
* ``coast``: the track was not updated by the last scan (occluded, merged, missed);
* ``swap``: the track is matched to another obstacle than the one it follows most of its life;
* ``steady``: the rest.

It also gives the floor: the RMSE with the ``no_info`` samples at the size of the velocity jump
and every other sample perfect; and the RMSE without the ``no_info`` samples (a breakdown: the
scored figure, ``track_vel_rmse_mps``, keeps every sample). The capture is cached (``--cache``);
``--fresh`` captures again after a change of code that the closed loop sees.

    PYTHONPATH=. python tools/track_breakdown.py lab_dynamic --seeds 7 1 2 [--fresh] [--set key=value ...]
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import math
import pickle
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

CAUSES = ("no_info", "reacquire", "birth", "coast", "swap", "steady")


@dataclasses.dataclass
class Capture:
    scenario: str
    seed: int
    params: object            # PerceptionParams of the run
    static_grid: object
    footprint_radius_m: float
    dt_s: float
    scans: list               # (cycle index, scan, pose, twist)
    cycle_t: list             # per cycle
    states: list              # per cycle: (M, 4) every moving obstacle
    visible: list             # per cycle: (M,) bool, the recorder's moving & visible
    radii: np.ndarray         # (M,)
    robot_xy: list            # per cycle
    result: dict              # the run's figures
    obstacles: list           # the world's obstacles (position of a pure function of time)


def capture(scenario_name: str, seed: int, config: str = "sim") -> Capture:
    from robotnav.config import load_config
    from robotnav.core import resources
    from robotnav.runtime.sim_harness import Mission
    from robotnav.runtime.wiring import build_sim_stack
    from robotnav.sim.scenario import load_scenario

    cfg = load_config(resources.resolve("config", config, "--config"))
    sc = load_scenario(resources.resolve("scenario", scenario_name, "scenario"),
                       cfg.geometry.footprint_radius_m, unknown_is_occupied=cfg.map.unknown_is_occupied)
    m = Mission(cfg, sc, seed=seed)
    rec = m.recorder
    scans: list = []
    cyc: list = []
    states_l: list = []
    vis_l: list = []
    xy_l: list = []
    holder: dict = {}

    def factory(ctx):
        stack = build_sim_stack(ctx)
        perc = stack.perception
        holder["perc"] = perc
        orig = perc.update

        def update(scan, pose, twist=None):
            scans.append((len(cyc), scan, pose, twist))
            return orig(scan, pose, twist) if twist is not None else orig(scan, pose)

        perc.update = update
        return stack

    orig_on_cycle = rec.on_cycle

    def on_cycle(t, stack):
        orig_on_cycle(t, stack)
        p = m.world.pose
        st = m.world.obstacle_states(t) if len(m.world.obstacles) else np.zeros((0, 4))
        tm = rec.truth_moving[-1] if rec.truth_moving else np.zeros((0, 5))
        vis = np.zeros(len(st), dtype=bool)
        for row in tm:
            vis |= (st[:, 0] == row[0]) & (st[:, 1] == row[1])
        cyc.append(t)
        states_l.append(st)
        vis_l.append(vis)
        xy_l.append((p.x, p.y))

    rec.on_cycle = on_cycle
    result = m.run(factory)
    perc = holder["perc"]
    dt = float(np.median(np.diff(cyc)))
    return Capture(scenario_name, seed, perc.params, perc.static_grid, perc.footprint_radius_m, dt,
                   scans, cyc, states_l, vis_l, rec._radii.copy(), xy_l, result,
                   list(m.world.obstacles.obstacles))


def _jumps(states: list, t: list, obstacles: list, jump_mps: float) -> list[list[tuple]]:
    """Per obstacle: (cycle time at which its true velocity was first seen to have jumped by more
    than ``jump_mps`` from the previous cycle, the exact moment of the jump, the velocity just
    before it). A walker turning round on a cycle's time reads 0 m/s at that cycle (a central
    difference): that and the next cycle's jump are one."""
    m = len(states[0]) if states else 0
    out: list[list[tuple]] = [[] for _ in range(m)]
    for k in range(1, len(states)):
        dv = np.hypot(*(states[k][:, 2:4] - states[k - 1][:, 2:4]).T)
        for j in np.flatnonzero(dv > jump_mps):
            o = obstacles[j]
            v0, v1 = states[k - 1][j, 2:4], states[k][j, 2:4]
            lo, hi = float(t[k - 1]), float(t[k])
            for _ in range(40):  # bisect: the velocity is piecewise constant
                mid = 0.5 * (lo + hi)
                v = np.array(o.velocity(mid, 1e-7))
                if np.sum((v - v0) ** 2) < np.sum((v - v1) ** 2):
                    lo = mid
                else:
                    hi = mid
            if out[j] and hi - out[j][-1][1] < 1.5 * (t[k] - t[k - 1]):
                continue  # the same jump, seen through the 0 m/s of the cycle on it
            before = np.array(o.velocity(hi - 2e-4, 1e-4))
            out[j].append((float(t[k]), hi, before))
    return out


def replay(cap: Capture, params=None, tracker_factory=None, settle_s: float = 0.5,
           speed_range=(0.3, 1.2), gate_m: float = 0.5, near_m: float = 4.0) -> dict:
    """Perception's inputs of ``cap`` through a fresh Perception; the figures and the breakdown."""
    from robotnav.perception.perception import Perception
    from robotnav.perception.scoring import score_tracks

    perc = Perception(params or cap.params, cap.static_grid, cap.footprint_radius_m)
    if tracker_factory is not None:
        perc.tracker = tracker_factory(params or cap.params)
    by_cycle = collections.defaultdict(list)
    for k, scan, pose, twist in cap.scans:
        by_cycle[k].append((scan, pose, twist))
    tracks_per_cycle: list = []
    # when each obstacle was last measured (the scan's processing cycle, the beams' mean time)
    meas_hist: list[list[tuple[float, float]]] = [[] for _ in range(len(cap.radii))]
    upd_ids: list[set] = []
    for k, t in enumerate(cap.cycle_t):
        ids: set = set()
        for scan, pose, twist in by_cycle.get(k, []):
            out = perc.update(scan, pose, twist)
            t_ref = out.stamp
            st_all = cap.states[k]
            for c in out.clusters:
                tm = t_ref + c.dt
                # the obstacle this cluster is of: nearest true centre at the beams' time
                if not len(st_all):
                    continue
                at = np.array([o.position(tm) for o in cap.obstacles])
                d = np.hypot(at[:, 0] - c.centre[0], at[:, 1] - c.centre[1])
                j = int(np.argmin(d))
                if d[j] <= gate_m + cap.radii[j]:
                    meas_hist[j].append((t, tm))
            ids = {s.id for s in perc.tracker._tracks if s.t_upd == t_ref}
        upd_ids.append(ids)
        tracks_per_cycle.append(perc.moving_tracks(t))
    truth = [np.column_stack([s[v], cap.radii[v]]) for s, v in zip(cap.states, cap.visible, strict=True)]
    fig = score_tracks(tracks_per_cycle, truth, robot_xy_per_cycle=np.array(cap.robot_xy),
                       dt_s=cap.dt_s, speed_range_mps=speed_range)
    jumps = _jumps(cap.states, cap.cycle_t, cap.obstacles, 0.3)
    # the track each obstacle is matched to most
    pairs = []
    for k, (tracks, st, vis) in enumerate(zip(tracks_per_cycle, cap.states, cap.visible, strict=True)):
        tr = [x for x in tracks if x.confirmed]
        idx = np.flatnonzero(vis)
        if not tr or not len(idx):
            continue
        tp = np.array([x.position for x in tr])
        d = np.hypot(tp[:, None, 0] - st[idx][None, :, 0], tp[:, None, 1] - st[idx][None, :, 1])
        rows, cols = linear_sum_assignment(d)
        for r, c in zip(rows, cols, strict=True):
            if d[r, c] <= gate_m:
                pairs.append((k, tr[r], int(idx[c])))
    owner_count: dict = collections.defaultdict(collections.Counter)
    for _, tr, j in pairs:
        owner_count[tr.id][j] += 1
    sse = collections.Counter()
    n = collections.Counter()
    floor_sse = 0.0
    n_vel = 0
    no_info_dt = []
    per_obst: collections.Counter = collections.Counter()
    for k, tr, j in pairs:
        t = cap.cycle_t[k]
        v = cap.states[k][j, 2:4]
        speed = math.hypot(*v)
        if not speed_range[0] <= speed <= speed_range[1]:
            continue
        n_vel += 1
        e2 = float(np.sum((tr.velocity - v) ** 2))
        past = [jj for jj in jumps[j] if jj[0] <= t + 1e-9]
        cause = None
        if past and t - past[-1][0] < settle_s - 1e-9:
            _, t_jump, prev = past[-1]
            # a measurement of it taken after the jump that the tracker has by now
            seen = any(tm > t_jump and tp <= t + 1e-9 for tp, tm in meas_hist[j])
            if not seen:
                cause = "no_info"
                floor_sse += float(np.sum((v - prev) ** 2))
                no_info_dt.append(t - t_jump)
            else:
                cause = "reacquire"
        if cause is None:
            if tr.age_s < 1.0:
                cause = "birth"
            elif tr.id not in upd_ids[k] and tr.misses > 0:
                cause = "coast"
            elif owner_count[tr.id].most_common(1)[0][0] != j:
                cause = "swap"
            else:
                cause = "steady"
        sse[cause] += e2
        n[cause] += 1
        per_obst[(j, cause)] += e2
    total = sum(sse.values())
    out = {"figures": fig, "n_vel": n_vel,
           "rmse_check": math.sqrt(total / n_vel) if n_vel else None,
           "rmse_with_info": (math.sqrt((total - sse["no_info"]) / (n_vel - n["no_info"]))
                              if n_vel > n["no_info"] else None),
           "floor_rmse": math.sqrt(floor_sse / n_vel) if n_vel else None,
           "by_cause": {c: {"n": n[c], "sse": round(sse[c], 3),
                            "rms": round(math.sqrt(sse[c] / n[c]), 3) if n[c] else None,
                            "share": round(sse[c] / total, 3) if total else None} for c in CAUSES},
           "no_info_cycles_after_jump_s": (np.percentile(no_info_dt, [50, 90, 100]).round(3).tolist()
                                           if no_info_dt else []),
           "sse_by_obstacle_and_cause": {f"{j}:{c}": round(v, 3) for (j, c), v in sorted(per_obst.items())},
           "stats": perc.stats()}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--seeds", type=int, nargs="+", default=[7])
    ap.add_argument("--cache", default="/tmp/track_breakdown")
    ap.add_argument("--fresh", action="store_true", help="capture again (after a code change: the "
                    "capture is a closed-loop run of the code at the time)")
    ap.add_argument("--set", action="append", default=[], help="perception key=value for the replay "
                    "(default: the config's perception section as the code reads it now)")
    a = ap.parse_args(argv)
    cache = Path(a.cache)
    cache.mkdir(parents=True, exist_ok=True)
    for seed in a.seeds:
        f = cache / f"{a.scenario}_{seed}.pkl"
        if f.exists() and not a.fresh:
            cap = pickle.loads(f.read_bytes())
        else:
            cap = capture(a.scenario, seed)
            f.write_bytes(pickle.dumps(cap))
        from robotnav.config import load_config
        from robotnav.core import resources
        params = load_config(resources.resolve("config", "sim", "--config")).perception
        if a.set:
            kv = {}
            for s in a.set:
                key, val = s.split("=", 1)
                cur = getattr(params, key)
                kv[key] = type(cur)(val) if not isinstance(cur, bool) else val.lower() in ("1", "true")
            params = dataclasses.replace(params, **kv)
        r = replay(cap, params)
        fig = r["figures"]
        print(f"{a.scenario} seed {seed}: closed loop vel rmse {cap.result.get('track_vel_rmse_mps')}, "
              f"replayed {fig['track_vel_rmse_mps']:.4f} (check {r['rmse_check']:.4f}, n {r['n_vel']}), "
              f"steady {fig['track_vel_rmse_steady_mps']:.4f}, floor {r['floor_rmse']:.4f}, "
              f"without no_info {r['rmse_with_info']:.4f}, "
              f"false {fig['false_tracks']}, pos {fig['track_pos_rmse_m']:.4f}, "
              f"missed {fig['missed_obstacle_s']:.2f} s")
        for c, d in r["by_cause"].items():
            print(f"   {c:10s} n {d['n']:4d}  sse {d['sse']:8.3f}  rms {d['rms']}  share {d['share']}")
        print(f"   no-info samples, time since the jump (p50/p90/max): {r['no_info_cycles_after_jump_s']}")
        print(f"   sse by obstacle:cause {r['sse_by_obstacle_and_cause']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
