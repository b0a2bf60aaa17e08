"""Weighted nonlinear least squares of effect parameters, with uncertainties that respect autocorrelation.

Residuals are divided by each channel's noise scale (`noise_scales`), so the
cost is a sum of squared noise units across signals of different units.
Parameters are fitted in units of their typical size (`Param.scale`) inside
their bounds (scipy's trust-region reflective solver).

Uncertainty: residuals at 200 Hz (and after the smoothing) are strongly
autocorrelated and the model is never exact, so the textbook (J^T J)^-1 s^2 is
far too optimistic.  `Fit.cov` is the block "sandwich" estimate
    (J^T J)^-1 (sum_b g_b g_b^T) (J^T J)^-1,   g_b = J_b^T r_b over time blocks of BLOCK_S,
which stays honest under autocorrelation and misfit.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.diagnosis.effects import PHYSICS, Vocabulary
from sim.diagnosis.model import Model

BLOCK_S = 5.0          # time blocks of the sandwich covariance: several correlation times of gusts and misfit
MAX_ITER = 30          # Levenberg-Marquardt iterations per fit (warm starts converge in a few)
FD_STEP = 1e-6         # forward-difference step of the Jacobian, in units of each parameter's scale
TOL = 1e-10            # relative cost decrease at which a fit has converged
NOISE_FLOOR = 1e-9


def noise_scales(res: dict[str, np.ndarray], valid: dict[str, np.ndarray], times: dict[str, np.ndarray],
                 lag_s: dict[str, float]) -> dict[str, float]:
    """Per channel: robust std of r(t + lag) - r(t), / sqrt 2, with the lag just beyond the smoothing window.

    The difference removes slow model error (what the effects are to explain)
    and, the lag being longer than the smoothing kernel, keeps the full noise
    variance instead of the small sample-to-sample change of a smoothed signal.
    """
    out = {}
    for c, r in res.items():
        v = valid[c]
        x, t = r[v], times[c][v]
        if len(x) < 10:
            out[c] = 1.0
            continue
        j = np.searchsorted(t, t + lag_s[c])
        ok = j < len(t)
        j = np.clip(j, 0, len(t) - 1)
        ok &= (t[j] - t) < 1.5 * lag_s[c]
        d = (x[j] - x)[ok]
        if len(d) < 10:
            d = np.diff(x)
        s = 1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0)
        out[c] = float(max(s, NOISE_FLOOR))
    return out


@dataclass
class Fit:
    theta: np.ndarray            # the full parameter vector (free ones fitted)
    free: np.ndarray             # indices into theta
    cov: np.ndarray              # covariance of theta[free], physical units
    cost: float                  # 0.5 * sum of squared normalised residuals over the fitted rows
    nfev: int
    success: bool

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))


def _jacobian(fun, z, r, zlo, zhi):
    Jt = np.empty((len(z), len(r)))        # a column per row (contiguous writes), then laid out as before
    for j in range(len(z)):
        h = FD_STEP if z[j] + FD_STEP <= zhi[j] else -FD_STEP
        zz = z.copy()
        zz[j] += h
        Jt[j] = (fun(zz) - r) / h
    return np.ascontiguousarray(Jt.T)


def levenberg_marquardt(fun, z0, zlo, zhi, max_iter: int = MAX_ITER):
    """Minimise 0.5 |fun(z)|^2 within the box [zlo, zhi] (steps projected onto it).

    A small dense problem (a handful of parameters, many residuals): the normal
    equations are cheap, the residual evaluations are what costs.  Returns
    (z, r(z), J at the last linearisation, evaluations, converged).
    """
    z = np.clip(np.asarray(z0, float), zlo, zhi)
    r = fun(z)
    cost = 0.5 * float(r @ r)
    lam = 1e-3
    nfev = 1
    J = _jacobian(fun, z, r, zlo, zhi)
    nfev += len(z)
    for _ in range(max_iter):
        A = J.T @ J
        g = J.T @ r
        d = np.maximum(np.diag(A), 1e-12 * max(float(np.max(np.diag(A))), 1e-300))
        accepted = False
        while lam < 1e12:
            try:
                step = -np.linalg.solve(A + lam * np.diag(d), g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            zt = np.clip(z + step, zlo, zhi)
            rt = fun(zt)
            nfev += 1
            ct = 0.5 * float(rt @ rt)
            if ct < cost:
                accepted = True
                break
            lam *= 5.0
        if not accepted:
            return z, r, J, nfev, True           # no descent left: a minimum (or the box edge)
        gain, moved = cost - ct, float(np.max(np.abs(zt - z)))
        z, r, cost = zt, rt, ct
        lam = max(lam / 3.0, 1e-9)
        if gain <= TOL * cost + 1e-12 or moved < 1e-9:
            return z, r, J, nfev, True
        J = _jacobian(fun, z, r, zlo, zhi)
        nfev += len(z)
    return z, r, J, nfev, False


class Fitter:
    """Fits chosen effects' parameters on chosen rows of chosen channels."""

    def __init__(self, model: Model, vocab: Vocabulary, sigma: dict[str, float]):
        self.model, self.vocab, self.sigma = model, vocab, sigma
        self.blocks = {c: np.floor((model.times[c] - model.sig.t[0]) / BLOCK_S).astype(int) for c in sigma}
        self._unit = {c: bool(np.all(x == 1.0)) for c, x in model.weight.items()}

    def vector(self, theta: np.ndarray, channels, masks: dict[str, np.ndarray], plan=None) -> np.ndarray:
        """The normalised residuals of `channels` on their `masks` rows, one vector: each row's residual times its
        relative noise weight over its channel's noise scale (`plan`: from `plan(channels, masks)`, made once
        per fit)."""
        chans, rows, weight, sigma = plan if plan is not None else self.plan(channels, masks)
        if not chans:
            return np.zeros(0)
        r = self.model.residuals(theta, chans)
        x = np.concatenate([r[c] for c in chans])[rows]
        return (x if weight is None else x * weight) / sigma

    def plan(self, channels, masks: dict[str, np.ndarray]):
        """What `vector` takes from the residuals: the channels the model has rows for, their masked rows in the
        channels' concatenation, and per row the weight (None: all 1) and the channel's noise scale.  (x * 1.0 and
        x / s per row are the per-channel arithmetic, bit for bit.)"""
        m = self.model
        has = {"physics": len(m.p_rows) > 0, "consistency": len(m.c_t) > 0}
        chans = [c for c in channels if has["physics" if c in PHYSICS else "consistency"]]
        rows, weight, sigma, start = [], [], [], 0
        for c in chans:
            k = np.flatnonzero(masks[c])
            rows.append(start + k)
            weight.append(m.weight[c][k])
            sigma.append(np.full(len(k), self.sigma[c]))
            start += len(m.times[c])
        if not chans:
            return [], None, None, None
        unit = all(self._unit.get(c) for c in chans)
        return chans, np.concatenate(rows), None if unit else np.concatenate(weight), np.concatenate(sigma)

    def fit(self, effects: list[str], theta0: np.ndarray, masks: dict[str, np.ndarray] | None = None,
            covariance: bool = True) -> Fit:
        """Fit the parameters of `effects` starting from theta0 (others held), on `masks` rows (default: all valid)."""
        vb = self.vocab
        free = vb.indices(effects)
        channels = [c for c in vb.channels(effects) if c in self.sigma]
        masks = masks or {c: self.model.valid[c] for c in channels}
        masks = {c: masks[c] & self.model.valid[c] for c in channels}
        scale = vb.scale[free]
        base = theta0.copy()
        lo, hi = vb.lo[free], vb.hi[free]
        x0 = np.clip(theta0[free], lo + 1e-9 * scale, hi - 1e-9 * scale)
        z0 = (x0 - base[free]) / scale
        zlo, zhi = (lo - base[free]) / scale, (hi - base[free]) / scale

        def theta_of(z):
            th = base.copy()
            th[free] = base[free] + z * scale
            return th

        plan = self.plan(channels, masks)

        def fun(z):
            return self.vector(theta_of(z), channels, masks, plan)

        if len(free) == 0:
            r = fun(np.zeros(0))
            return Fit(theta0.copy(), free, np.zeros((0, 0)), 0.5 * float(r @ r), 1, True)
        z, r, J, nfev, ok = levenberg_marquardt(fun, z0, zlo, zhi)
        theta = theta_of(z)
        cov = np.full((len(free), len(free)), np.inf)
        if covariance:
            cov = self._sandwich(J, r, channels, masks) * np.outer(scale, scale)
        return Fit(theta, free, cov, 0.5 * float(r @ r), nfev, ok)

    def _sandwich(self, J: np.ndarray, r: np.ndarray, channels, masks) -> np.ndarray:
        blocks = np.concatenate([self.blocks[c][masks[c]] for c in channels])
        JtJ = J.T @ J
        try:
            A = np.linalg.pinv(JtJ, rcond=1e-12)
        except np.linalg.LinAlgError:
            return np.full(JtJ.shape, np.inf)
        g = J * r[:, None]
        ub, inv = np.unique(blocks, return_inverse=True)
        G = np.zeros((len(ub), J.shape[1]))
        np.add.at(G, inv, g)
        meat = G.T @ G
        cov = A @ meat @ A
        # a direction the data does not constrain at all has no finite uncertainty
        w, V = np.linalg.eigh(JtJ)
        if w.min() <= 1e-10 * max(w.max(), 1e-300):
            cov = cov + V[:, w <= 1e-10 * max(w.max(), 1e-300)] @ V[:, w <= 1e-10 * max(w.max(), 1e-300)].T * 1e12
        return cov
