"""Camera placement optimizer (beyond the thesis: its "future work").

Problem: given the room (walls, ceiling, mounting limit), the flyable zone, the
sensor and a camera budget, choose mounts on the walls/ceiling and aim
directions.  Objective, compared lexicographically:

1. primary: the fraction of samples of the flyable volume (the zone's
   rectangle at ``sample_heights_m``, ``sample_spacing_m`` apart) that are
   *tracked* -- seen by >= ``min_cameras`` cameras within their FOV, with a
   non-singular pseudorange geometry;
2. secondary: the ``pdop_percentile``-th (nearest-rank) pseudorange PDOP over
   the tracked samples, lower is better.

Search, deterministic for a given config and seed:

* **candidates** = mounts x aims.  Mounts: points along every wall at
  ``wall_spacing_m`` and ``wall_heights_m`` (``wall_inset_m`` off the wall), and
  a ceiling grid at ``ceiling_spacing_m``; aims: the centres of a ``grid``
  split of the zone at ``aims.heights_m``, giving yaw/pitch (image rows level).
* **greedy**: add the candidate with the largest truncated-coverage gain
  sum_p [min(n_p + v_p, k) - min(n_p, k)] (views added where fewer than k
  cameras see the sample; this is what makes the first cameras, which cannot
  yet track anything, comparable), ties broken by the objective itself.
* **refinement** (coordinate descent / pattern search): visit the cameras in a
  seeded random order; for each try yaw +-step, pitch +-step and moving to a
  neighbouring mount on the same surface (within ``neighbour_radius_m``),
  keep the best move that improves the objective.  After a sweep with no
  improvement the angle steps halve; stop below ``min_step_deg``, after
  ``max_sweeps`` sweeps or ``max_evaluations`` evaluations (deterministic
  bounds) or, as a safety net only, ``max_seconds``.

``keep`` cameras (e.g. the existing ten) are always in the set and never move;
then the budget counts them too.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from sim.dop.cameras import CameraArray, rotation_from_yaw_pitch_roll, yaw_pitch_towards
from sim.dop.config import CameraFileConfig, PlacementSettings
from sim.dop.dop import DEFAULT_RCOND, in_fov, sym3_inverse_diag
from sim.dop.maps import axis

SURFACES = ("wall_x_min", "wall_x_max", "wall_y_min", "wall_y_max", "ceiling")
_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))  # xx yy zz xy xz yz
_CHUNK = 64  # candidates evaluated together in the greedy tie-break (bounds memory)


# --------------------------------------------------------------------------- geometry of the search
@dataclass(frozen=True)
class Mounts:
    """Candidate mounting points: positions (M,3) in W, m; surface index (M,) into SURFACES."""

    positions: np.ndarray
    surface: np.ndarray


def candidate_mounts(cfg: CameraFileConfig, s: PlacementSettings) -> Mounts:
    room, m = cfg.room, s.mounts
    (x0, x1), (y0, y1) = room.x_m, room.y_m
    pos, surf = [], []
    for h in m.wall_heights_m:
        if h > room.max_mount_height_m:
            raise ValueError(f"wall height {h} m is above the mounting limit {room.max_mount_height_m} m")
        ys = axis(y0 + m.corner_clearance_m, y1 - m.corner_clearance_m, m.wall_spacing_m)
        xs = axis(x0 + m.corner_clearance_m, x1 - m.corner_clearance_m, m.wall_spacing_m)
        for wall, pts in (
            (0, [(x0 + m.wall_inset_m, y, h) for y in ys]),
            (1, [(x1 - m.wall_inset_m, y, h) for y in ys]),
            (2, [(x, y0 + m.wall_inset_m, h) for x in xs]),
            (3, [(x, y1 - m.wall_inset_m, h) for x in xs]),
        ):
            pos += pts
            surf += [wall] * len(pts)
    if m.ceiling_spacing_m > 0:
        z = room.max_mount_height_m - m.ceiling_drop_m
        sp = m.ceiling_spacing_m
        # cell centres: keeps ceiling mounts off the walls
        xs = np.arange(x0 + sp / 2, x1, sp)
        ys = np.arange(y0 + sp / 2, y1, sp)
        for x in xs:
            for y in ys:
                pos.append((x, y, z))
                surf.append(4)
    return Mounts(np.array(pos, dtype=float), np.array(surf, dtype=int))


def aim_points(cfg: CameraFileConfig, s: PlacementSettings) -> np.ndarray:
    """(A,3) aim points: centres of a grid split of the flyable zone, at each aim height."""
    (x0, x1), (y0, y1) = cfg.flyable_zone.x_m, cfg.flyable_zone.y_m
    nx, ny = s.aims.grid
    xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    return np.array([(x, y, z) for z in s.aims.heights_m for y in ys for x in xs], dtype=float)


def sample_points(cfg: CameraFileConfig, s: PlacementSettings) -> np.ndarray:
    """(P,3) samples of the flyable volume on which the objective is measured."""
    xs = axis(*cfg.flyable_zone.x_m, s.sample_spacing_m)
    ys = axis(*cfg.flyable_zone.y_m, s.sample_spacing_m)
    gx, gy = np.meshgrid(xs, ys)
    return np.concatenate([np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)]) for z in s.sample_heights_m])


# --------------------------------------------------------------------------- objective
@dataclass(frozen=True)
class Objective:
    """tracked_fraction (primary, higher better) and pdop_pct (secondary, lower better) plus context."""

    tracked: int
    points: int
    pdop_pct: float
    pdop_max: float
    pdop_median: float

    @property
    def tracked_fraction(self) -> float:
        return self.tracked / self.points

    def key(self) -> tuple:
        """Larger is better."""
        return (self.tracked, -self.pdop_pct if math.isfinite(self.pdop_pct) else -math.inf)

    def as_dict(self, percentile: float) -> dict:
        fin = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731
        return {
            "tracked_fraction": self.tracked_fraction,
            "tracked_points": self.tracked,
            "points": self.points,
            f"pdop_p{percentile:g}": fin(self.pdop_pct),
            "pdop_max": fin(self.pdop_max),
            "pdop_median": fin(self.pdop_median),
        }


def _pdop_from_sums(m, count, k, rcond):
    """PDOP (...,P) with +inf where untracked, from normal-matrix entries m (6,...,P)."""
    gxx, gyy, gzz, ok = sym3_inverse_diag(*m, rcond=rcond)
    tracked = ok & (count >= k)
    with np.errstate(invalid="ignore"):
        return np.where(tracked, np.sqrt(np.abs(gxx + gyy + gzz)), np.inf), tracked


def _best_of_batch(m, count, k, pct, rcond) -> tuple[int, tuple]:
    """Index and key of the best member of a batch (m (6,B,P), count (B,P)) without a full sort."""
    pdop, tracked = _pdop_from_sums(m, count, k, rcond)
    n = tracked.sum(axis=-1)
    rows = np.flatnonzero(n == n.max())
    n_best = int(n[rows[0]])
    if n_best == 0:
        return int(rows[0]), (0, -math.inf)
    rank = max(1, math.ceil(pct / 100.0 * n_best))
    vals = np.partition(pdop[rows], rank - 1, axis=-1)[:, rank - 1]
    j = int(np.argmin(vals))  # first minimum: deterministic tie-break by candidate order
    return int(rows[j]), (n_best, -float(vals[j]))


def _objectives(m, count, k, pct, rcond) -> list[Objective]:
    """Objective for a batch: m (6,B,P), count (B,P)."""
    pdop, tracked = _pdop_from_sums(m, count, k, rcond)
    n = tracked.sum(axis=-1)
    srt = np.sort(pdop, axis=-1)
    out = []
    for i in range(srt.shape[0]):
        ni = int(n[i])
        if ni == 0:
            out.append(Objective(0, srt.shape[1], math.inf, math.inf, math.inf))
            continue
        rank = max(1, math.ceil(pct / 100.0 * ni))  # nearest-rank percentile
        out.append(Objective(ni, srt.shape[1], float(srt[i, rank - 1]), float(srt[i, ni - 1]), float(srt[i, (ni - 1) // 2])))
    return out


class _Scene:
    """Precomputed per-mount lines of sight to the samples, so a camera costs one FOV test."""

    def __init__(self, points, mounts: Mounts, tan_h, tan_v, k, pct, rcond):
        self.points, self.mounts = points, mounts
        self.tan_h, self.tan_v = np.array([tan_h]), np.array([tan_v])
        self.k, self.pct, self.rcond = k, pct, rcond
        d = points[None, :, :] - mounts.positions[:, None, :]  # (M,P,3)
        r2 = np.einsum("mpk,mpk->mp", d, d)
        self.d = d
        u = d / np.sqrt(r2)[..., None]
        self.uu = np.stack([u[..., i] * u[..., j] for i, j in _PAIRS], axis=1)  # (M,6,P)

    def visible(self, mount: int, rot: np.ndarray) -> np.ndarray:
        """(P,) bool for one camera at mount index `mount` with rotation rot (3,3)."""
        d = self.d[mount]
        return in_fov(d[None, :, 0], d[None, :, 1], d[None, :, 2], rot[None], self.tan_h, self.tan_v)[0]

    def objective(self, m, count) -> Objective:
        return _objectives(m[:, None, :], count[None, :], self.k, self.pct, self.rcond)[0]


@dataclass
class _Cam:
    mount: int
    yaw: float
    pitch: float
    vis: np.ndarray = field(repr=False)

    def rotation(self):
        return rotation_from_yaw_pitch_roll(self.yaw, self.pitch)


# --------------------------------------------------------------------------- result
@dataclass(frozen=True)
class PlacementResult:
    cameras: CameraArray                  # chosen set (kept cameras first)
    surfaces: tuple[str, ...]             # mount surface per camera ("kept" for kept cameras)
    before: Objective | None              # the reference set (e.g. ASEIL), if given
    after_greedy: Objective
    after: Objective
    greedy_evaluations: int               # candidate sets scored by the greedy tie-break
    evaluations: int                      # candidate moves scored by the refinement
    sweeps: int
    seconds: float
    stopped_by: str
    candidates: int
    samples: int
    log: list[str] = field(default_factory=list)


def evaluate_set(cams: CameraArray, points: np.ndarray, s: PlacementSettings, rcond: float = DEFAULT_RCOND) -> Objective:
    """The objective for an arbitrary camera set (FOV-limited, pseudorange PDOP)."""
    from sim.dop.dop import pseudorange_dop

    res = pseudorange_dop(points, cams, ideal=False, min_cameras=s.min_cameras, rcond=rcond)
    pdop = np.where(res.tracked, res.pdop, np.inf)
    n = int(res.tracked.sum())
    if n == 0:
        return Objective(0, len(points), math.inf, math.inf, math.inf)
    srt = np.sort(pdop)
    rank = max(1, math.ceil(s.pdop_percentile / 100.0 * n))
    return Objective(n, len(points), float(srt[rank - 1]), float(srt[n - 1]), float(srt[(n - 1) // 2]))


def optimize(cfg: CameraFileConfig, s: PlacementSettings, budget: int, keep: CameraArray | None = None,
             reference: CameraArray | None = None, progress: Callable[[str], None] | None = None,
             rcond: float = DEFAULT_RCOND) -> PlacementResult:
    """Choose `budget` cameras (including `keep`) for the room and zone of `cfg`; see the module docstring."""
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    n_keep = len(keep) if keep is not None else 0
    if budget < 1:
        raise ValueError("camera budget must be >= 1")
    if budget < n_keep:
        raise ValueError(f"budget {budget} is smaller than the {n_keep} cameras to keep")
    points = sample_points(cfg, s)
    mounts = candidate_mounts(cfg, s)
    aims = aim_points(cfg, s)
    tan_h = math.tan(math.radians(cfg.sensor.hfov_deg) / 2)
    tan_v = math.tan(math.radians(cfg.sensor.vfov_deg) / 2)
    scene = _Scene(points, mounts, tan_h, tan_v, s.min_cameras, s.pdop_percentile, rcond)
    k, P = s.min_cameras, len(points)
    before = evaluate_set(reference, points, s, rcond) if reference is not None else None
    if before is not None:
        say(f"reference set: {len(reference)} cameras, tracked {before.tracked_fraction:.3f}, PDOP p{s.pdop_percentile:g} {before.pdop_pct:.3g}")

    # candidate poses: every mount aimed at every aim point
    yaw, pitch = yaw_pitch_towards(mounts.positions[:, None, :], aims[None, :, :])  # (M,A)
    cand_mount = np.repeat(np.arange(len(mounts.positions)), len(aims))
    cand_yaw, cand_pitch = yaw.ravel(), pitch.ravel()
    rots = rotation_from_yaw_pitch_roll(cand_yaw, cand_pitch)
    cand_vis = np.stack([scene.visible(mi, r) for mi, r in zip(cand_mount, rots)])  # (C,P)
    say(f"{len(mounts.positions)} mounts x {len(aims)} aims = {len(cand_mount)} candidates, {P} samples")

    # state: sums of the kept cameras
    m = np.zeros((6, P))
    count = np.zeros(P, dtype=np.int64)
    if keep is not None:
        vis_keep = np.stack([
            in_fov(*(points - p).T[:, None, :], r[None], keep.tan_half_h[i:i + 1], keep.tan_half_v[i:i + 1])[0]
            for i, (p, r) in enumerate(zip(keep.positions, keep.rotations))
        ])
        d = points[None] - keep.positions[:, None]
        u = d / np.linalg.norm(d, axis=-1, keepdims=True)
        for j, (a, b) in enumerate(_PAIRS):
            m[j] = np.einsum("np,np->p", vis_keep * u[..., a], u[..., b])
        count += vis_keep.sum(axis=0)

    chosen: list[_Cam] = []
    greedy_evals = evals = 0
    for step in range(budget - n_keep):
        need = (count < k).astype(np.int64)
        gain = cand_vis @ need
        tied = np.flatnonzero(gain == gain.max())
        best_i, best_key = None, None
        for c0 in range(0, len(tied), _CHUNK):
            idx = tied[c0:c0 + _CHUNK]
            mb = m[:, None, :] + cand_vis[idx][None, :, :] * scene.uu[cand_mount[idx]].transpose(1, 0, 2)
            cb = count[None, :] + cand_vis[idx]
            i, key = _best_of_batch(mb, cb, k, s.pdop_percentile, rcond)
            greedy_evals += len(idx)
            if best_key is None or key > best_key:
                best_i, best_key = int(idx[i]), key
        mi = int(cand_mount[best_i])
        cam = _Cam(mi, float(cand_yaw[best_i]), float(cand_pitch[best_i]), cand_vis[best_i].copy())
        m += cam.vis * scene.uu[mi]
        count += cam.vis
        chosen.append(cam)
        ob = scene.objective(m, count)
        say(f"greedy {n_keep + step + 1}/{budget}: {SURFACES[mounts.surface[mi]]} at {np.round(mounts.positions[mi], 2).tolist()}, "
            f"tracked {ob.tracked_fraction:.3f}, PDOP p{s.pdop_percentile:g} {ob.pdop_pct:.3g}")
    after_greedy = scene.objective(m, count)

    # refinement
    neighbours = _neighbours(mounts, s.refine.neighbour_radius_m)
    rng = np.random.default_rng(s.seed)
    ystep, pstep = math.radians(s.refine.yaw_step_deg), math.radians(s.refine.pitch_step_deg)
    min_step = math.radians(s.refine.min_step_deg)
    current = after_greedy
    sweeps, stopped_by = 0, "converged"
    while chosen:
        if ystep < min_step and pstep < min_step:
            stopped_by = "converged"
            break
        if sweeps >= s.refine.max_sweeps:
            stopped_by = "max_sweeps"
            break
        sweeps += 1
        improved = False
        for j in rng.permutation(len(chosen)):
            cam = chosen[j]
            m_wo = m - cam.vis * scene.uu[cam.mount]
            c_wo = count - cam.vis
            moves = [(cam.mount, cam.yaw + dy, cam.pitch) for dy in (-ystep, ystep)]
            moves += [(cam.mount, cam.yaw, float(np.clip(cam.pitch + dp, -math.pi / 2, 0.0))) for dp in (-pstep, pstep)]
            moves += [(int(nb), cam.yaw, cam.pitch) for nb in neighbours[cam.mount]]
            best = None
            for mount, yw, pt in moves:
                if evals >= s.refine.max_evaluations or time.perf_counter() - t0 > s.max_seconds:
                    break
                vis = scene.visible(mount, rotation_from_yaw_pitch_roll(yw, pt))
                ob = scene.objective(m_wo + vis * scene.uu[mount], c_wo + vis)
                evals += 1
                if ob.key() > (best[0].key() if best else current.key()):
                    best = (ob, _Cam(mount, yw, pt, vis))
            if best is not None:
                current, chosen[j] = best
                m = m_wo + best[1].vis * scene.uu[best[1].mount]
                count = c_wo + best[1].vis
                improved = True
        if evals >= s.refine.max_evaluations:
            stopped_by = "max_evaluations"
            break
        if time.perf_counter() - t0 > s.max_seconds:
            stopped_by = "max_seconds"
            break
        say(f"refine sweep {sweeps}: tracked {current.tracked_fraction:.3f}, PDOP p{s.pdop_percentile:g} {current.pdop_pct:.3g}, "
            f"steps {math.degrees(ystep):.2g}/{math.degrees(pstep):.2g} deg, {evals} evaluations")
        if not improved:
            ystep, pstep = ystep / 2, pstep / 2

    sensor = cfg.sensor
    new = CameraArray.from_poses(
        mounts.positions[[c.mount for c in chosen]].reshape(-1, 3),
        np.array([c.rotation() for c in chosen]).reshape(-1, 3, 3),
        sensor,
        [f"opt{i + 1}" for i in range(len(chosen))],
    )
    cams = keep.concat(new) if keep is not None else new
    surfaces = ("kept",) * n_keep + tuple(SURFACES[mounts.surface[c.mount]] for c in chosen)
    final = evaluate_set(cams, points, s, rcond)  # independent re-evaluation through the public DOP code
    seconds = time.perf_counter() - t0
    say(f"done in {seconds:.1f} s ({stopped_by}): tracked {final.tracked_fraction:.3f}, PDOP p{s.pdop_percentile:g} {final.pdop_pct:.3g}")
    return PlacementResult(cams, surfaces, before, after_greedy, final, greedy_evals, evals, sweeps, seconds, stopped_by,
                           len(cand_mount), P)


def _neighbours(mounts: Mounts, radius: float) -> list[np.ndarray]:
    """For each mount, the other mounts on the same surface within `radius` (m), nearest first."""
    out = []
    for i, (p, s) in enumerate(zip(mounts.positions, mounts.surface)):
        d = np.linalg.norm(mounts.positions - p, axis=1)
        idx = np.flatnonzero((mounts.surface == s) & (d <= radius) & (np.arange(len(d)) != i))
        out.append(idx[np.argsort(d[idx], kind="stable")])
    return out
