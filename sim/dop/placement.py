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
* **greedy**: add the candidate (on a free mount: one camera per mount) with
  the largest truncated-coverage gain
  sum_p [min(n_p + v_p, k) - min(n_p, k)] (views added where fewer than k
  cameras see the sample; this is what makes the first cameras, which cannot
  yet track anything, comparable), ties broken by the objective itself.
* **exchange** (``exchange_sweeps`` sweeps): visit the cameras in a seeded
  random order; take each out and put back the best free candidate if that
  beats the current objective.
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
from sim.dop.dop import DEFAULT_RCOND, in_fov, pseudorange_dop, sym3_inverse_diag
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
    greedy_evaluations: int               # candidate sets scored by the greedy and the exchange phase
    evaluations: int                      # candidate moves scored by the refinement
    sweeps: int
    seconds: float
    stopped_by: str
    candidates: int
    samples: int
    log: list[str] = field(default_factory=list)


def evaluate_set(cams: CameraArray, points: np.ndarray, s: PlacementSettings, rcond: float = DEFAULT_RCOND) -> Objective:
    """The objective for an arbitrary camera set (FOV-limited, pseudorange PDOP)."""
    res = pseudorange_dop(points, cams, ideal=False, min_cameras=s.min_cameras, rcond=rcond)
    pdop = np.where(res.tracked, res.pdop, np.inf)
    n = int(res.tracked.sum())
    if n == 0:
        return Objective(0, len(points), math.inf, math.inf, math.inf)
    srt = np.sort(pdop)
    rank = max(1, math.ceil(s.pdop_percentile / 100.0 * n))
    return Objective(n, len(points), float(srt[rank - 1]), float(srt[n - 1]), float(srt[(n - 1) // 2]))


class _Search:
    """Mutable search state: candidate table, the normal-matrix sums and counts of the current set."""

    def __init__(self, cfg: CameraFileConfig, s: PlacementSettings, rcond: float, t0: float):
        self.s, self.rcond, self.t0 = s, rcond, t0
        self.points = sample_points(cfg, s)
        self.mounts = candidate_mounts(cfg, s)
        aims = aim_points(cfg, s)
        tan_h = math.tan(math.radians(cfg.sensor.hfov_deg) / 2)
        tan_v = math.tan(math.radians(cfg.sensor.vfov_deg) / 2)
        self.scene = _Scene(self.points, self.mounts, tan_h, tan_v, s.min_cameras, s.pdop_percentile, rcond)
        # candidate poses: every mount aimed at every aim point
        yaw, pitch = yaw_pitch_towards(self.mounts.positions[:, None, :], aims[None, :, :])  # (M,A)
        self.cand_mount = np.repeat(np.arange(len(self.mounts.positions)), len(aims))
        self.cand_yaw, self.cand_pitch = yaw.ravel(), pitch.ravel()
        rots = rotation_from_yaw_pitch_roll(self.cand_yaw, self.cand_pitch)
        self.cand_vis = np.stack([self.scene.visible(mi, r) for mi, r in zip(self.cand_mount, rots)])  # (C,P)
        self.n_aims = len(aims)
        self.m = np.zeros((6, len(self.points)))
        self.count = np.zeros(len(self.points), dtype=np.int64)
        self.chosen: list[_Cam] = []
        self.batch_evals = 0
        self.move_evals = 0

    def out_of_time(self) -> bool:
        return time.perf_counter() - self.t0 > self.s.max_seconds

    def add_fixed(self, cams: CameraArray) -> None:
        """Fold cameras that never move (e.g. the existing rig) into the sums."""
        for p, r, th, tv in zip(cams.positions, cams.rotations, cams.tan_half_h, cams.tan_half_v):
            d = self.points - p
            vis = in_fov(d[None, :, 0], d[None, :, 1], d[None, :, 2], r[None], th[None], tv[None])[0]
            u = d / np.linalg.norm(d, axis=1, keepdims=True)
            for j, (a, b) in enumerate(_PAIRS):
                self.m[j] += vis * u[:, a] * u[:, b]
            self.count += vis

    def objective(self) -> Objective:
        return self.scene.objective(self.m, self.count)

    def candidate(self, i: int) -> _Cam:
        return _Cam(int(self.cand_mount[i]), float(self.cand_yaw[i]), float(self.cand_pitch[i]), self.cand_vis[i].copy())

    def without(self, cam: _Cam):
        return self.m - cam.vis * self.scene.uu[cam.mount], self.count - cam.vis

    def set_camera(self, j: int | None, cam: _Cam, m_base, c_base) -> None:
        """Put `cam` at slot j (None: append) on top of sums m_base/c_base that exclude slot j."""
        self.m = m_base + cam.vis * self.scene.uu[cam.mount]
        self.count = c_base + cam.vis
        if j is None:
            self.chosen.append(cam)
        else:
            self.chosen[j] = cam

    def best_candidate(self, idx: np.ndarray, m_base, c_base):
        """Best (index, key) among candidates idx added to the sums m_base/c_base, in chunks."""
        best_i, best_key = None, None
        for c0 in range(0, len(idx), _CHUNK):
            sub = idx[c0:c0 + _CHUNK]
            mb = m_base[:, None, :] + self.cand_vis[sub][None, :, :] * self.scene.uu[self.cand_mount[sub]].transpose(1, 0, 2)
            i, key = _best_of_batch(mb, c_base[None, :] + self.cand_vis[sub], self.s.min_cameras, self.s.pdop_percentile, self.rcond)
            self.batch_evals += len(sub)
            if best_key is None or key > best_key:
                best_i, best_key = int(sub[i]), key
        return best_i, best_key

    def free(self, except_slot: int | None = None) -> np.ndarray:
        """Candidate indices on mounts not used by the chosen cameras (one camera per mount)."""
        taken = [c.mount for i, c in enumerate(self.chosen) if i != except_slot]
        return np.flatnonzero(~np.isin(self.cand_mount, taken))


def _greedy(st: _Search, n_add: int, say) -> None:
    """Add n_add cameras, each maximising the truncated-coverage gain, ties broken by the objective."""
    k, pct = st.s.min_cameras, st.s.pdop_percentile
    for _ in range(n_add):
        free = st.free()
        if len(free) == 0:
            raise ValueError(f"only {len(st.chosen)} free mounts; refine the mount grid")
        gain = st.cand_vis[free] @ (st.count < k).astype(np.int64)
        i, _ = st.best_candidate(free[gain == gain.max()], st.m, st.count)
        st.set_camera(None, st.candidate(i), st.m, st.count)
        ob, mi = st.objective(), st.chosen[-1].mount
        say(f"greedy {len(st.chosen)}: {SURFACES[st.mounts.surface[mi]]} at {np.round(st.mounts.positions[mi], 2).tolist()}, "
            f"tracked {ob.tracked_fraction:.3f}, PDOP p{pct:g} {ob.pdop_pct:.3g}")


def _exchange(st: _Search, rng, say) -> bool:
    """Exchange sweeps; returns False if the time limit cut them short."""
    current, n_swaps, pct = st.objective(), 0, st.s.pdop_percentile
    for sweep in range(st.s.refine.exchange_sweeps):
        swapped = False
        for j in rng.permutation(len(st.chosen)):
            if st.out_of_time():
                return False
            m_wo, c_wo = st.without(st.chosen[j])
            i, key = st.best_candidate(st.free(except_slot=j), m_wo, c_wo)
            if i is not None and key > current.key():
                st.set_camera(j, st.candidate(i), m_wo, c_wo)
                current = st.objective()
                n_swaps += 1
                swapped = True
        say(f"exchange sweep {sweep + 1}: tracked {current.tracked_fraction:.3f}, PDOP p{pct:g} {current.pdop_pct:.3g}, {n_swaps} exchanges")
        if not swapped:
            break
    return True


def _pattern_search(st: _Search, mounts: Mounts, rng, say) -> tuple[int, str]:
    """Coordinate descent on yaw, pitch and neighbouring mounts with halving steps; returns (sweeps, stop reason)."""
    r = st.s.refine
    neighbours = _neighbours(mounts, r.neighbour_radius_m)
    ystep, pstep, min_step = math.radians(r.yaw_step_deg), math.radians(r.pitch_step_deg), math.radians(r.min_step_deg)
    current, sweeps = st.objective(), 0
    while st.chosen:
        if ystep < min_step and pstep < min_step:
            return sweeps, "converged"
        if sweeps >= r.max_sweeps:
            return sweeps, "max_sweeps"
        sweeps += 1
        improved = False
        for j in rng.permutation(len(st.chosen)):
            cam = st.chosen[j]
            m_wo, c_wo = st.without(cam)
            taken = {c.mount for c in st.chosen}
            moves = [(cam.mount, cam.yaw + dy, cam.pitch) for dy in (-ystep, ystep)]
            moves += [(cam.mount, cam.yaw, float(np.clip(cam.pitch + dp, -math.pi / 2, 0.0))) for dp in (-pstep, pstep)]
            moves += [(int(nb), cam.yaw, cam.pitch) for nb in neighbours[cam.mount] if int(nb) not in taken]
            best = None
            for mount, yw, pt in moves:
                if st.move_evals >= r.max_evaluations or st.out_of_time():
                    break
                vis = st.scene.visible(mount, rotation_from_yaw_pitch_roll(yw, pt))
                ob = st.scene.objective(m_wo + vis * st.scene.uu[mount], c_wo + vis)
                st.move_evals += 1
                if ob.key() > (best[0].key() if best else current.key()):
                    best = (ob, _Cam(mount, yw, pt, vis))
            if best is not None:
                current = best[0]
                st.set_camera(j, best[1], m_wo, c_wo)
                improved = True
        if st.move_evals >= r.max_evaluations:
            return sweeps, "max_evaluations"
        if st.out_of_time():
            return sweeps, "max_seconds"
        say(f"refine sweep {sweeps}: tracked {current.tracked_fraction:.3f}, PDOP p{st.s.pdop_percentile:g} "
            f"{current.pdop_pct:.3g}, steps {math.degrees(ystep):.2g}/{math.degrees(pstep):.2g} deg, {st.move_evals} evaluations")
        if not improved:
            ystep, pstep = ystep / 2, pstep / 2
    return sweeps, "converged"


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
    st = _Search(cfg, s, rcond, t0)
    before = evaluate_set(reference, st.points, s, rcond) if reference is not None else None
    if before is not None:
        say(f"reference set: {len(reference)} cameras, tracked {before.tracked_fraction:.3f}, "
            f"PDOP p{s.pdop_percentile:g} {before.pdop_pct:.3g}")
    say(f"{len(st.mounts.positions)} mounts x {st.n_aims} aims = {len(st.cand_mount)} candidates, {len(st.points)} samples")
    if keep is not None:
        st.add_fixed(keep)

    _greedy(st, budget - n_keep, say)
    after_greedy = st.objective()
    rng = np.random.default_rng(s.seed)  # the only randomness: the order cameras are visited in
    if _exchange(st, rng, say):
        sweeps, stopped_by = _pattern_search(st, st.mounts, rng, say)
    else:
        sweeps, stopped_by = 0, "max_seconds"

    new = CameraArray.from_poses(
        st.mounts.positions[[c.mount for c in st.chosen]].reshape(-1, 3),
        np.array([c.rotation() for c in st.chosen]).reshape(-1, 3, 3),
        cfg.sensor,
        [f"opt{i + 1}" for i in range(len(st.chosen))],
    )
    cams = keep.concat(new) if keep is not None else new
    surfaces = ("kept",) * n_keep + tuple(SURFACES[st.mounts.surface[c.mount]] for c in st.chosen)
    final = evaluate_set(cams, st.points, s, rcond)  # independent re-evaluation through the public DOP code
    seconds = time.perf_counter() - t0
    say(f"done in {seconds:.1f} s ({stopped_by}): tracked {final.tracked_fraction:.3f}, PDOP p{s.pdop_percentile:g} {final.pdop_pct:.3g}")
    return PlacementResult(cams, surfaces, before, after_greedy, final, st.batch_evals, st.move_evals, sweeps, seconds,
                           stopped_by, len(st.cand_mount), len(st.points))


def _neighbours(mounts: Mounts, radius: float) -> list[np.ndarray]:
    """For each mount, the other mounts on the same surface within `radius` (m), nearest first."""
    out = []
    for i, (p, s) in enumerate(zip(mounts.positions, mounts.surface)):
        d = np.linalg.norm(mounts.positions - p, axis=1)
        idx = np.flatnonzero((mounts.surface == s) & (d <= radius) & (np.arange(len(d)) != i))
        out.append(idx[np.argsort(d[idx], kind="stable")])
    return out
