"""Blocked cross-validation and forward selection of effects.

Residuals at 200 Hz are autocorrelated, so held-out data must be held out in
time: the rows are cut into `blocks` contiguous time blocks (equal numbers of
rows), assigned to `folds` round-robin so that every fold spans the whole
flight (take-off, cruise, height steps, landing).  A fold's model is fitted on
the other folds' rows, minus `guard_s` around each held-out block, and scored
on its own rows.  Every row is held out exactly once, so a cross-validated
residual exists for every row: the "held-out fit".

Forward selection: at each step every remaining effect is fitted jointly with
the effects already chosen (in-sample, to rank them), the best `prescreen`
are cross-validated, and one is kept only if on held-out data
  * its own signals' squared error falls by `min_relative_gain` or more,
  * the gain is consistent over the held-out blocks (`_consistency_z` >= min_block_z),
  * one of its parameters differs from nominal by `min_parameter_z` standard deviations.
Every parameter costs `parameter_penalty` (in squared noise units) off the
held-out gain, so an extra parameter must earn its place on data it was not
fitted on.  Candidates whose held-out gains are not significantly different
(paired over blocks, or within `tie_fraction`) are indistinguishable: the one
with fewer parameters is kept and the others are reported with it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.diagnosis.effects import Vocabulary
from sim.diagnosis.fitting import Fit, Fitter
from sim.diagnosis.model import Model
from sim.diagnosis.parallel import IN_PROCESS, FitPool, Shared
from sim.diagnosis.settings import Selection


@dataclass
class CVResult:
    effects: list[str]
    fit: Fit                                  # on all rows, with covariance
    fold_thetas: list[np.ndarray]
    heldout: dict[str, np.ndarray]            # cross-validated residual of every channel row
    block_sse: np.ndarray                     # (blocks, channels) normalised held-out squared error

    @property
    def theta(self) -> np.ndarray:
        return self.fit.theta


@dataclass
class Candidate:
    effect: str
    cv: CVResult
    gain: float                  # held-out normalised SSE reduction, all channels
    block_gain: np.ndarray       # per block
    z: float                     # mean block gain / its standard error
    relative_gain: float         # on the effect's own channels
    std: np.ndarray              # parameter standard deviations (max of sandwich and fold jackknife)
    parameter_z: float
    n_params: int = 0
    accepted: bool = False
    reason: str = ""
    ties: list[str] = field(default_factory=list)
    tie_details: list[dict] = field(default_factory=list)
    tie_z: float | None = None
    outside: str = ""            # why the fit is a sign of physics outside the vocabulary ("" if it is not)

    def penalised_gain(self, penalty: float) -> float:
        return self.gain - penalty * self.n_params


def n_blocks(sel: Selection, span_s: float) -> int:
    """The number of cross-validation blocks of a flight whose compared rows span span_s seconds.

    `sel.blocks`, or more so that no block is longer than `sel.max_block_s`: with a fixed count, a long flight's
    blocks are long, and a short transient that alone shows an effect (a hover's climb for a height scale or
    drag) falls in one block and one fold; that fold's fit, trained without it, leaves the parameter free, and
    the spread over the folds called it unidentifiable (60 s hovers named the height scale in about 25 % of
    flights, 15 and 30 s ones in all).
    """
    return max(sel.blocks, int(np.ceil(span_s / sel.max_block_s))) if sel.max_block_s > 0 else sel.blocks


class CrossValidation:
    """Blocks, folds and held-out evaluation for one Model."""

    def __init__(self, model: Model, fitter: Fitter, sel: Selection):
        self.model, self.fitter, self.sel = model, fitter, sel
        self.channels = list(fitter.sigma)
        times = np.concatenate([model.times[c][model.valid[c]] for c in self.channels])
        times = np.sort(times)
        self.n_blocks = n_blocks(sel, float(times[-1] - times[0]) if len(times) else 0.0)
        q = np.linspace(0, 1, self.n_blocks + 1)
        self.edges = np.quantile(times, q)
        self.edges[0], self.edges[-1] = -np.inf, np.inf
        self.block = {c: np.clip(np.searchsorted(self.edges, model.times[c], side="right") - 1, 0, self.n_blocks - 1)
                      for c in self.channels}
        self.train = []
        self.test = []
        for f in range(sel.folds):
            held = [b for b in range(self.n_blocks) if b % sel.folds == f]
            tr, te = {}, {}
            for c in self.channels:
                t = model.times[c]
                is_held = np.isin(self.block[c], held)
                near = np.zeros(len(t), bool)
                for b in held:
                    lo, hi = self.edges[b], self.edges[b + 1]
                    near |= (t > lo - sel.guard_s) & (t < hi + sel.guard_s)
                tr[c] = model.valid[c] & ~is_held & ~near
                te[c] = model.valid[c] & is_held
            self.train.append(tr)
            self.test.append(te)

    def block_sse(self, res: dict[str, np.ndarray]) -> np.ndarray:
        out = np.zeros((self.n_blocks, len(self.channels)))
        for j, c in enumerate(self.channels):
            v = self.model.valid[c]
            r = res[c][v] * self.model.weight[c][v] / self.fitter.sigma[c]
            np.add.at(out[:, j], self.block[c][v], r * r)
        return out

    def nominal(self, theta: np.ndarray) -> CVResult:
        res = self.model.residuals(theta, self.channels)
        fit = Fit(theta.copy(), np.zeros(0, int), np.zeros((0, 0)), 0.0, 0, True)
        return CVResult([], fit, [theta.copy()] * self.sel.folds, res, self.block_sse(res))

    def run(self, effects: list[str], theta_start: np.ndarray) -> CVResult:
        return self.run_many([(effects, theta_start)])[0]

    def run_many(self, jobs: list[tuple[list[str], np.ndarray]], pool: FitPool = IN_PROCESS,
                 shared: Shared | None = None) -> list[CVResult]:
        """`run` for several (effects, start) at once: the fits on all rows, then every fold of every one, each
        a task of `pool` (shared: this CrossValidation as `pool.share` gave it; None shares it now)."""
        shared = shared or pool.share(self)
        fits = pool.map(_full_fit, shared, [(list(e), th) for e, th in jobs])
        thetas = pool.map(_fold_fit, shared, [(list(e), fit.theta, f) for (e, _), fit in zip(jobs, fits)
                                              for f in range(self.sel.folds)])
        out = []
        for k, ((effects, _), fit) in enumerate(zip(jobs, fits)):
            held = {c: np.zeros(len(self.model.times[c])) for c in self.channels}
            fold_thetas = thetas[k * self.sel.folds:(k + 1) * self.sel.folds]
            for f, th in enumerate(fold_thetas):
                res = self.model.residuals(th, self.channels)
                for c in self.channels:
                    held[c][self.test[f][c]] = res[c][self.test[f][c]]
            out.append(CVResult(list(effects), fit, fold_thetas, held, self.block_sse(held)))
        return out


# the pool's tasks (module level: a worker finds them by name); cv is the shared CrossValidation
def _full_fit(cv: CrossValidation, effects: list[str], theta_start: np.ndarray) -> Fit:
    return cv.fitter.fit(effects, theta_start, covariance=True)


def _fold_fit(cv: CrossValidation, effects: list[str], theta: np.ndarray, fold: int) -> np.ndarray:
    return cv.fitter.fit(effects, theta, masks=cv.train[fold], covariance=False).theta


def _screen_fit(cv: CrossValidation, effects: list[str], theta0: np.ndarray) -> Fit:
    return cv.fitter.fit(effects, theta0, covariance=False)


def _paired_z(a: np.ndarray, b: np.ndarray) -> float:
    """Total of the paired block differences a - b over its robust standard error.

    The spread comes from the median absolute deviation: an effect that lives in
    a few blocks (ground effect near the floor) has a few huge gains and many
    near zero, and must not look "inconsistent" for it.
    """
    d = np.asarray(a, float) - np.asarray(b, float)
    mad = 1.4826 * np.median(np.abs(d - np.median(d)))
    se = mad * np.sqrt(len(d))
    total = float(d.sum())
    if se <= 0:
        return np.inf if total > 0 else (0.0 if total == 0 else -np.inf)
    return total / se


def _consistency_z(gain_b: np.ndarray) -> float:
    """Total held-out gain over the spread of the blocks where the candidate made things worse.

    A real effect helps (or at worst does nothing) in every block, strongly
    where it is excited and slightly elsewhere, so its worsened blocks are few
    and small; a fit to noise worsens about half of the blocks as much as it
    improves the others (z of order 1).
    """
    g = np.asarray(gain_b, float)
    neg = np.minimum(g, 0.0)
    s = np.sqrt(np.mean(neg * neg))
    s = max(s, 1e-3 * float(np.mean(np.abs(g))), 1e-12)
    return float(g.sum() / (np.sqrt(len(g)) * s))


class ForwardSelection:
    """Greedy forward selection over the vocabulary with blocked-CV acceptance (module doc)."""

    def __init__(self, model: Model, vocab: Vocabulary, fitter: Fitter, cv: CrossValidation, sel: Selection,
                 available: list[str], progress=None, pool: FitPool = IN_PROCESS):
        self.model, self.vocab, self.fitter, self.cv, self.sel = model, vocab, fitter, cv, sel
        self.pool = pool
        self.available = available
        self.progress = progress or (lambda frac, msg: None)
        self.ch_index = {c: j for j, c in enumerate(cv.channels)}
        self.steps: list[dict] = []

    def _own(self, effect: str) -> list[int]:
        return [self.ch_index[c] for c in self.vocab[effect].channels if c in self.ch_index]

    def evaluate(self, effect: str, cand: CVResult, base: CVResult) -> Candidate:
        gain_b = (base.block_sse - cand.block_sse).sum(axis=1)
        own = self._own(effect)
        base_own = base.block_sse[:, own].sum()
        rel = float((base.block_sse[:, own] - cand.block_sse[:, own]).sum() / base_own) if base_own > 0 else 0.0
        sl = self.vocab.slices[effect]
        free = list(cand.fit.free)
        pos = [free.index(i) for i in range(sl.start, sl.stop)]
        std_sw = cand.fit.std[pos]
        ft = np.array([th[sl] for th in cand.fold_thetas])
        k = len(ft)
        std_jk = np.sqrt((k - 1) / k * ((ft - ft.mean(axis=0)) ** 2).sum(axis=0))
        std = np.maximum(std_sw, std_jk)
        dev = np.abs(cand.theta[sl] - self.vocab.nominal[sl])
        pz = float(np.max(np.where(std > 0, dev / np.where(std > 0, std, 1), np.inf)))
        c = Candidate(effect, cand, float(gain_b.sum()), gain_b, _consistency_z(gain_b), rel, std, pz,
                      n_params=len(self.vocab[effect].params))
        c.outside = self._outside(effect, cand, base, own)
        return c

    def _outside(self, effect: str, cand: CVResult, base: CVResult, own: list[int]) -> str:
        """Why this fit cannot be the physics it names: a parameter a real vehicle cannot have, or a fit that
        makes another signal's held-out data worse (the effect explains one signal at another's expense)."""
        for p, v in zip(self.vocab[effect].params, cand.theta[self.vocab.slices[effect]]):
            lo, hi = p.plausible_range
            if not lo <= v <= hi:
                return f"fitted {p.name} = {v:.4g} is outside the plausible range [{lo:.4g}, {hi:.4g}]"
        for c, j in self.ch_index.items():
            if j in own:
                continue
            b, a = base.block_sse[:, j].sum(), cand.block_sse[:, j].sum()
            if b > 0 and a > (1.0 + self.sel.max_other_worsening) * b and (a - b) > self.sel.parameter_penalty:
                return f"it worsens the held-out fit of {c} by {100 * (a / b - 1):.0f} %"
        return ""

    def _accept(self, c: Candidate) -> None:
        s = self.sel
        if c.outside:
            c.reason = f"not a finding: {c.outside} (physics outside the vocabulary?)"
        elif c.penalised_gain(s.parameter_penalty) <= 0:
            c.reason = f"held-out gain {c.gain:.1f} does not pay for {c.n_params} parameter(s)"
        elif c.relative_gain < s.min_relative_gain:
            c.reason = f"held-out gain {100 * c.relative_gain:.1f} % < {100 * s.min_relative_gain:.0f} %"
        elif c.z < s.min_block_z:
            c.reason = f"gain not consistent over held-out blocks (z = {c.z:.1f})"
        elif c.parameter_z < s.min_parameter_z:
            c.reason = f"parameters not identifiable (largest deviation {c.parameter_z:.1f} std)"
        else:
            c.accepted = True
            c.reason = "improves held-out data"

    def run(self) -> tuple[list[Candidate], CVResult, CVResult]:
        """(accepted candidates in order, the nominal CV result, the final CV result)."""
        vb = self.vocab
        nominal = self.cv.nominal(vb.nominal.copy())
        base = nominal
        chosen: list[Candidate] = []
        selected: list[str] = []
        n_steps = self.sel.max_findings
        s_min_gain = self.sel.min_relative_gain
        self.outside: list[dict] = []
        shared = self.pool.share(self.cv)       # the model goes to the workers once for all the steps
        for step in range(n_steps):
            cands = [e for e in self.available if e not in selected]
            if not cands:
                break
            self.progress(step / n_steps, f"step {step + 1}: screening {len(cands)} effects")
            starts, gains0 = [], []
            for e in cands:
                th0 = base.theta.copy()
                th0[vb.slices[e]] = vb.start[vb.slices[e]]
                chans = [c for c in vb.channels(selected + [e]) if c in self.fitter.sigma]
                masks = {c: self.model.valid[c] for c in chans}
                r0 = self.fitter.vector(base.theta, chans, masks)
                starts.append((selected + [e], th0))
                gains0.append(0.5 * float(r0 @ r0))
            fits = self.pool.map(_screen_fit, shared, starts)
            ranked = [(g0 - f.cost, e, f) for g0, e, f in zip(gains0, cands, fits)]
            ranked.sort(key=lambda x: -x[0])
            record = {"step": step + 1, "screened": {e: g for g, e, _ in ranked}, "cross_validated": {}}
            evaluated: list[Candidate] = []
            flagged: list[Candidate] = []
            top = [r for r in ranked[:self.sel.prescreen] if r[0] > 0]
            self.progress((step + 0.5) / n_steps, f"step {step + 1}: cross-validating {len(top)} effects")
            cvrs = self.cv.run_many([(selected + [e], f.theta) for _, e, f in top], self.pool, shared)
            for (g, e, f), cvr in zip(top, cvrs):
                c = self.evaluate(e, cvr, base)
                self._accept(c)
                evaluated.append(c)
                record["cross_validated"][e] = {"gain": c.gain, "relative_gain": c.relative_gain, "z": c.z,
                                                "parameter_z": c.parameter_z, "accepted": c.accepted, "reason": c.reason}
                if c.outside and c.relative_gain >= s_min_gain:
                    flagged.append(c)
            self.steps.append(record)
            winner = self._choose(evaluated)
            # an implausible fit is a sign of physics outside the vocabulary only where no plausible effect
            # explains as much: it would have won this step
            for c in flagged:
                if (winner is None or c.gain > winner.gain) and c.effect not in {o["effect"] for o in self.outside}:
                    self.outside.append({"effect": c.effect, "step": step + 1, "reason": c.outside,
                                         "parameters": self.vocab.get(c.cv.theta, c.effect),
                                         "held_out_gain": c.relative_gain})
            for c in evaluated:
                record["cross_validated"][c.effect]["tie_z"] = c.tie_z
            record["chosen"] = winner.effect if winner is not None else None
            if winner is None:
                break
            chosen.append(winner)
            selected.append(winner.effect)
            base = winner.cv
        return chosen, nominal, base

    def _choose(self, evaluated: list[Candidate]) -> Candidate | None:
        """Best held-out gain among the accepted; ties (not significantly different) go to the simpler effect."""
        pen = self.sel.parameter_penalty
        acc = sorted([c for c in evaluated if c.accepted], key=lambda c: -c.penalised_gain(pen))
        if not acc:
            return None
        best = acc[0]
        group = [best]
        for c in acc[1:] + [c for c in evaluated if not c.accepted and c.gain > 0]:
            z = _paired_z(best.block_gain, c.block_gain)
            c.tie_z = z
            if z < self.sel.tie_z or (best.gain - c.gain) < self.sel.tie_fraction * best.gain:
                group.append(c)
        group_acc = [c for c in group if c.accepted]
        winner = min(group_acc, key=lambda c: (c.n_params, -c.penalised_gain(pen)))
        winner.ties = [c.effect for c in group if c is not winner]
        winner.tie_details = [{"effect": c.effect, "held_out_gain_ratio": c.gain / winner.gain if winner.gain else None,
                               "difference_z": c.tie_z if c is not best else None} for c in group if c is not winner]
        return winner
