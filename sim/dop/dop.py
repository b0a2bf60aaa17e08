"""Dilution of precision of a camera rig at many points at once (dop.md).

Two models, vectorised over P points and N cameras:

* ``pseudorange_dop`` -- the thesis' model (eq. 36-45): each visible camera is
  a range source; H has rows u_i^T (unit line of sight from camera i to the
  point), G = (H^T W H)^-1 (W = I by default: sigma = 1, uncorrelated),
  GDOP = PDOP = sqrt(tr G) (no clock term: one shared clock),
  HDOP = sqrt(Gxx + Gyy), VDOP = sqrt(Gzz).  Dimensionless; >= 3 cameras.
* ``pseudorange_clock_dop`` -- diagnostic only: the same with the GPS-style
  fourth unknown (a common range bias / clock term, a column of ones in H),
  which the thesis' text says is zero for one shared clock.  Its position block
  is (A - b b^T / n)^-1 with A = sum w u u^T, b = sum w u, n = sum w (Schur
  complement); GDOP adds the time term.  >= 4 cameras.  docs/experiments/dop.md
  shows it, not the 3-state model, reproduces the thesis' VDOP/HDOP of 2-8.
* ``bearing_covariance`` -- triangulation: camera i adds the information
  (I - u_i u_i^T) / (rho_i^2 sigma_i^2), sigma_i its angular noise in rad; the
  position covariance C is the inverse of the sum.  The result fields hold
  1-sigma errors in metres: sqrt(tr C), sqrt(Cxx + Cyy), sqrt(Czz).  >= 2 cameras.

A point is *tracked* when at least ``min_cameras`` cameras see it and its 3x3
normal matrix is not singular (det / (trace/3)^3 > rcond; e.g. two cameras at
one spot count as one direction).  Untracked points get NaN.

Both models only need, per point, the six distinct entries of
sum_i w_i d_i d_i^T / |d_i|^2 (d_i = point - camera i), so that is all we form.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.dop.cameras import CameraArray

DEFAULT_RCOND = 1e-9
# Work on blocks of points so the (N, block) temporaries stay in cache; measured
# ~4x faster than one (N, P) pass for the 200 x 200 x 10 case (bench/bench_dop.py).
_BLOCK_ELEMENTS = 65536


@dataclass(frozen=True)
class DopResult:
    """Per-point results, arrays of shape (P,) (or the grid's shape after ``reshape``).

    Pseudorange model: gdop..vdop are DOPs (dimensionless).  Bearing model: they
    are 1-sigma position errors in metres (gdop = pdop).  count = visible cameras.
    """

    gdop: np.ndarray
    pdop: np.ndarray
    hdop: np.ndarray
    vdop: np.ndarray
    count: np.ndarray
    tracked: np.ndarray
    model: str

    @property
    def ratio(self) -> np.ndarray:
        """VDOP / HDOP: vertical over horizontal error."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.vdop / self.hdop

    def reshape(self, shape) -> "DopResult":
        keys = ("gdop", "pdop", "hdop", "vdop", "count", "tracked")
        return DopResult(*(getattr(self, k).reshape(shape) for k in keys), self.model)


def in_fov(dx, dy, dz, rotations, tan_h, tan_v) -> np.ndarray:
    """True where offsets d = point - camera (W, arrays (N,B)) fall on each camera's image rectangle.

    rotations (N,3,3) R_world_from_camera; tan_h, tan_v (N,) tangents of the half
    angles.  q = R^T d is the point in the camera frame (x right, y down, z forward).
    """
    r = rotations
    qz = r[:, 0, 2, None] * dx + r[:, 1, 2, None] * dy + r[:, 2, 2, None] * dz
    qx = r[:, 0, 0, None] * dx + r[:, 1, 0, None] * dy + r[:, 2, 0, None] * dz
    qy = r[:, 0, 1, None] * dx + r[:, 1, 1, None] * dy + r[:, 2, 1, None] * dz
    return (qz > 0) & (np.abs(qx) <= tan_h[:, None] * qz) & (np.abs(qy) <= tan_v[:, None] * qz)


def _blocks(n_points: int, n_cams: int):
    step = max(256, _BLOCK_ELEMENTS // max(n_cams, 1))
    for i in range(0, n_points, step):
        yield slice(i, min(i + step, n_points))


def _offsets(pts, cams: CameraArray):
    c = cams.positions
    return pts[None, :, 0] - c[:, 0, None], pts[None, :, 1] - c[:, 1, None], pts[None, :, 2] - c[:, 2, None]


def _visible(dx, dy, dz, r2, cams: CameraArray, ideal: bool) -> np.ndarray:
    nonzero = r2 > 0  # a camera does not see a point sitting on its lens
    if ideal:
        return nonzero
    return nonzero & in_fov(dx, dy, dz, cams.rotations, cams.tan_half_h, cams.tan_half_v)


def visibility(points, cams: CameraArray, ideal: bool = False) -> np.ndarray:
    """(N,P) bool: camera i sees point p (points (P,3) in W, m)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    out = np.empty((len(cams), len(pts)), dtype=bool)
    for b in _blocks(len(pts), len(cams)):
        dx, dy, dz = _offsets(pts[b], cams)
        out[:, b] = _visible(dx, dy, dz, dx * dx + dy * dy + dz * dz, cams, ideal)
    return out


def sym3_inverse_diag(xx, yy, zz, xy, xz, yz, rcond=DEFAULT_RCOND):
    """Diagonal of the inverse of symmetric 3x3 matrices given by their entries, plus a non-singular mask."""
    cxx = yy * zz - yz * yz
    cyy = xx * zz - xz * xz
    czz = xx * yy - xy * xy
    det = xx * cxx - xy * (xy * zz - yz * xz) + xz * (xy * yz - yy * xz)
    scale = ((xx + yy + zz) / 3.0) ** 3
    ok = (scale > 0) & (det > rcond * scale)  # scale > 0: rounding can leave an empty matrix at -1e-17
    inv_det = np.where(ok, 1.0 / np.where(ok, det, 1.0), np.nan)
    return cxx * inv_det, cyy * inv_det, czz * inv_det, ok


def sym3_inverse(xx, yy, zz, xy, xz, yz):
    """All six entries of the inverse of symmetric 3x3 matrices (NaN where det = 0), same order."""
    cxx = yy * zz - yz * yz
    cyy = xx * zz - xz * xz
    czz = xx * yy - xy * xy
    cxy = xz * yz - xy * zz
    cxz = xy * yz - xz * yy
    cyz = xy * xz - xx * yz
    det = xx * cxx + xy * cxy + xz * cxz
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(det != 0, 1.0 / np.where(det != 0, det, 1.0), np.nan)
    return cxx * inv, cyy * inv, czz * inv, cxy * inv, cxz * inv, cyz * inv


def _accumulate(points, cams: CameraArray, ideal: bool, weights, kind: str):
    """Per-point normal-matrix entries (6,P) and visible counts, block by block.

    kind "pseudorange": sum w u u^T; "bearing": sum (I - u u^T)/(rho sigma)^2;
    "clock": pseudorange with the clock unknown eliminated, plus (4,P) extra
    rows b_x, b_y, b_z, n for the time term.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    n, p = len(cams), len(pts)
    if weights is not None:
        weights = np.broadcast_to(np.asarray(weights, dtype=float).reshape(n, -1), (n, p))
    m = np.zeros((6, p))
    extra = np.zeros((4, p)) if kind == "clock" else None
    count = np.zeros(p, dtype=np.int64)
    for b in _blocks(p, n):
        dx, dy, dz = _offsets(pts[b], cams)
        r2 = dx * dx + dy * dy + dz * dz
        vis = _visible(dx, dy, dz, r2, cams, ideal)
        w = vis if weights is None else vis * weights[:, b]
        # s d d^T with s = w / rho^2 is w u u^T
        s = np.divide(w, r2, out=np.zeros(r2.shape), where=vis)
        if kind == "bearing":
            a = s * (1.0 / cams.sigma_rad[:, None] ** 2)  # 1 / (rho^2 sigma^2)
            s = a / np.where(vis, r2, 1.0)                  # a u u^T = (a / rho^2) d d^T
            iso = a.sum(axis=0)
        sx, sy = s * dx, s * dy
        blk = m[:, b]
        blk[0] = np.einsum("np,np->p", sx, dx)
        blk[1] = np.einsum("np,np->p", sy, dy)
        blk[2] = np.einsum("np,np->p", s * dz, dz)
        blk[3] = np.einsum("np,np->p", sx, dy)
        blk[4] = np.einsum("np,np->p", sx, dz)
        blk[5] = np.einsum("np,np->p", sy, dz)
        if kind == "bearing":  # information = a I - a u u^T
            blk[:] = -blk
            blk[:3] += iso
        if kind == "clock":  # b = sum w u, n = sum w
            wr = np.divide(w, np.sqrt(r2), out=np.zeros(r2.shape), where=vis)
            extra[0, b] = np.einsum("np,np->p", wr, dx)
            extra[1, b] = np.einsum("np,np->p", wr, dy)
            extra[2, b] = np.einsum("np,np->p", wr, dz)
            extra[3, b] = np.asarray(w, dtype=float).sum(axis=0)
        count[b] = vis.sum(axis=0)
    if kind == "clock":  # Schur complement: position block of the 4x4 inverse is (A - b b^T / n)^-1
        bx, by, bz, n_w = extra
        inv_n = np.divide(1.0, n_w, out=np.zeros(p), where=n_w > 0)
        for j, (u, v) in enumerate(((bx, bx), (by, by), (bz, bz), (bx, by), (bx, bz), (by, bz))):
            m[j] -= u * v * inv_n
    return m, count, extra


def _finish(m, count, min_cameras, rcond, model, extra=None) -> DopResult:
    gxx, gyy, gzz, ok = sym3_inverse_diag(*m, rcond=rcond)
    tracked = ok & (count >= min_cameras)
    with np.errstate(invalid="ignore"):
        pdop = np.where(tracked, np.sqrt(gxx + gyy + gzz), np.nan)
        hdop = np.where(tracked, np.sqrt(gxx + gyy), np.nan)
        vdop = np.where(tracked, np.sqrt(gzz), np.nan)
        gdop = pdop
        if extra is not None:  # time term of the 4x4 inverse: 1/n + b^T S^-1 b / n^2
            bx, by, bz, n_w = extra
            sxx, syy, szz, sxy, sxz, syz = sym3_inverse(*m)
            quad = sxx * bx * bx + syy * by * by + szz * bz * bz + 2 * (sxy * bx * by + sxz * bx * bz + syz * by * bz)
            gtt = np.divide(1.0, n_w, out=np.full(n_w.shape, np.nan), where=n_w > 0) * (1.0 + quad / np.where(n_w > 0, n_w, 1.0))
            gdop = np.where(tracked, np.sqrt(pdop**2 + gtt), np.nan)
    return DopResult(gdop, pdop, hdop, vdop, count, tracked, model)


def pseudorange_dop(points, cams: CameraArray, ideal: bool = False, min_cameras: int = 3,
                    weights=None, rcond: float = DEFAULT_RCOND) -> DopResult:
    """The thesis' DOP at points (P,3) in W.

    weights: optional (N,) or (N,P) inverse error variances -- the W of the
    weighted solution (H^T W H)^-1 H^T W dP; default equal weights.
    """
    m, count, _ = _accumulate(points, cams, ideal, weights, "pseudorange")
    return _finish(m, count, min_cameras, rcond, "pseudorange")


def pseudorange_clock_dop(points, cams: CameraArray, ideal: bool = False, min_cameras: int = 4,
                          weights=None, rcond: float = DEFAULT_RCOND) -> DopResult:
    """Diagnostic: pseudorange DOP with a common clock/range-bias unknown (H = [u^T 1]); see the module docstring."""
    m, count, extra = _accumulate(points, cams, ideal, weights, "clock")
    return _finish(m, count, min_cameras, rcond, "pseudorange_clock", extra)


def bearing_covariance(points, cams: CameraArray, ideal: bool = False, min_cameras: int = 2,
                       rcond: float = DEFAULT_RCOND) -> DopResult:
    """Triangulation 1-sigma errors (m) at points (P,3): C = [sum_i (I - u_i u_i^T)/(rho_i^2 sigma_i^2)]^-1."""
    m, count, _ = _accumulate(points, cams, ideal, None, "bearing")
    return _finish(m, count, min_cameras, rcond, "bearing")


# model name -> (function, least number of cameras it can use)
MODELS = {
    "pseudorange": (pseudorange_dop, 3),
    "bearing": (bearing_covariance, 2),
    "pseudorange_clock": (pseudorange_clock_dop, 4),
}


def evaluate(points, cams: CameraArray, model: str = "pseudorange", ideal: bool = False,
             min_cameras: int | None = None, rcond: float = DEFAULT_RCOND) -> DopResult:
    """Dispatch on the model name; min_cameras defaults to the model's least number (3, 2 or 4)."""
    if model not in MODELS:
        raise ValueError(f"unknown DOP model {model!r}; choose from {list(MODELS)}")
    fn, least = MODELS[model]
    return fn(points, cams, ideal, least if min_cameras is None else max(min_cameras, least), rcond=rcond)
