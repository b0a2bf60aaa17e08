"""The diagnosis vocabulary: the registry's effects (sim/effects/) bound to one vehicle config.

Each effect's canonical model is its `apply` on the model quantities
(sim/effects/base.py), the same rule the simulator uses (sim/vehicle.py); here
is the fit's bookkeeping: the parameters as the real vehicle's values (not
differences from nominal), their nominal values for a given vehicle config,
search bounds, a typical scale (the fit works in units of it), a start value
where the nominal is a poor start, and the plausible range.

All effects' parameters together form one vector `theta` (`Vocabulary.nominal`);
an effect that is "off" keeps its nominal values, which reproduce the nominal
model exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.config import SimConfig
from sim.effects import EFFECT_NAMES, REGISTRY, Effect as Spec, Param, Quantities
from sim.effects.base import ACC_C, ACC_P, CHANNELS, CONSISTENCY, GYRO_C, PHYSICS, ROT  # noqa: F401 (re-exported)

CHANNEL_INFO = {   # what each residual compares, and its unit
    "acc_x": ("accelerometer x minus the model's body specific force", "m/s^2"),
    "acc_y": ("accelerometer y minus the model's body specific force", "m/s^2"),
    "acc_z": ("accelerometer z minus the model's thrust / mass", "m/s^2"),
    "ang_acc_x": ("roll acceleration (gyro derivative) minus the model's moment / inertia", "rad/s^2"),
    "ang_acc_y": ("pitch acceleration (gyro derivative) minus the model's moment / inertia", "rad/s^2"),
    "ang_acc_z": ("yaw acceleration (gyro derivative) minus the model's moment / inertia", "rad/s^2"),
    "gyro_vs_mocap_x": ("gyro p minus the body rate from the motion-capture attitude", "rad/s"),
    "gyro_vs_mocap_y": ("gyro q minus the body rate from the motion-capture attitude", "rad/s"),
    "gyro_vs_mocap_z": ("gyro r minus the body rate from the motion-capture attitude", "rad/s"),
    "acc_vs_mocap_x": ("accelerometer x minus the motion-capture acceleration in B", "m/s^2"),
    "acc_vs_mocap_y": ("accelerometer y minus the motion-capture acceleration in B", "m/s^2"),
    "acc_vs_mocap_z": ("accelerometer z minus the motion-capture acceleration in B", "m/s^2"),
    "mocap_z_vs_sonar": ("motion-capture height minus the tilt-corrected sonar height", "m"),
}

@dataclass(frozen=True)
class VocabularyEntry:
    """One registry effect as an entry of the diagnosis vocabulary: its parameters for this vehicle, the signals it changes."""

    name: str
    params: tuple[Param, ...]
    channels: tuple[str, ...]      # residual signals the effect changes
    needs: tuple[str, ...]         # inputs it cannot be tested without: mocap, consistency (IMU and mocap), battery, sonar
    kind: str                      # "physics" or "sensor"
    spec: Spec


def vocabulary(cfg: SimConfig) -> list[VocabularyEntry]:
    """The registry's effects with nominal values from the vehicle config, in registry order."""
    return [VocabularyEntry(e.name, tuple(e.params(cfg)), e.channels, e.needs, e.kind, e) for e in REGISTRY.values()]


class Vocabulary:
    """The effects of one vehicle config and the layout of the joint parameter vector theta."""

    def __init__(self, cfg: SimConfig):
        self.effects = {e.name: e for e in vocabulary(cfg)}
        self._q0 = Quantities.nominal(cfg)
        self.slices: dict[str, slice] = {}
        i = 0
        for e in self.effects.values():
            self.slices[e.name] = slice(i, i + len(e.params))
            i += len(e.params)
        self.size = i
        allp = [p for e in self.effects.values() for p in e.params]
        self.nominal = np.array([p.nominal for p in allp])
        self.lo = np.array([p.lo for p in allp])
        self.hi = np.array([p.hi for p in allp])
        self.scale = np.array([p.scale for p in allp])
        self.start = np.array([p.start if p.start is not None else p.nominal for p in allp])
        self._owner = np.concatenate([np.full(len(e.params), k) for k, e in enumerate(self.effects.values())]
                                     or [np.zeros(0, int)]).astype(int)
        self._names = {e.name: tuple(p.name for p in e.params) for e in self.effects.values()}
        self._skippable = self._nominal_no_ops()
        self._last: tuple[bytes | None, Quantities | None] = (None, None)

    def _apply(self, e: VocabularyEntry, values, q: Quantities) -> None:
        e.spec.apply(dict(zip(self._names[e.name], np.asarray(values, float).tolist())), q)

    def _nominal_no_ops(self) -> set[int]:
        """The effects `quantities` may leave out while their parameters are nominal: applied at nominal they leave
        every quantity bit for bit as it was, and no other effect writes what they write (so the order of
        application cannot matter).  Found by applying each, at nominal and moved off it, to the nominal q."""
        def state(q):
            return {k: np.array(getattr(q, k), dtype=float).tobytes() for k in q.__slots__}

        base = state(self._q0)
        writes, same = [], []
        for name, e in self.effects.items():
            sl = self.slices[name]
            q = self._q0.copy()
            self._apply(e, self.nominal[sl], q)
            same.append(state(q) == base)
            moved = np.clip(self.nominal[sl] + 0.37 * self.scale[sl], self.lo[sl], self.hi[sl])
            q = self._q0.copy()
            self._apply(e, np.where(moved == self.nominal[sl], self.lo[sl], moved), q)
            writes.append({k for k, v in state(q).items() if v != base[k]})
        out = set()
        for k, w in enumerate(writes):
            if same[k] and w and not any(w & o for j, o in enumerate(writes) if j != k):
                out.add(k)
        return out

    def __getitem__(self, name: str) -> VocabularyEntry:
        return self.effects[name]

    def indices(self, names) -> np.ndarray:
        return np.concatenate([np.arange(self.size)[self.slices[n]] for n in names]) if names else np.zeros(0, int)

    def get(self, theta: np.ndarray, name: str) -> dict[str, float]:
        e = self.effects[name]
        return {p.name: float(x) for p, x in zip(e.params, theta[self.slices[name]])}

    def quantities(self, theta: np.ndarray) -> Quantities:
        """The model quantities with every effect's parameters from theta applied (nominal theta: nominal model).

        The last theta's quantities are returned again for the same theta (a joint fit asks once per flight with
        one shared vocabulary): shared, so callers must not write into them."""
        key = theta.tobytes()
        if key == self._last[0]:
            return self._last[1]
        q = self._q0.copy()
        moved = set(self._owner[theta != self.nominal].tolist())     # an effect at nominal and a no-op: skipped
        values = theta.tolist()
        for k, (name, e) in enumerate(self.effects.items()):
            if k in moved or k not in self._skippable:
                e.spec.apply(dict(zip(self._names[name], values[self.slices[name]])), q)
        self._last = (key, q)
        return q

    def channels(self, names) -> tuple[str, ...]:
        out = []
        for n in names:
            out += [c for c in self.effects[n].channels if c not in out]
        return tuple(c for c in CHANNELS if c in out)
