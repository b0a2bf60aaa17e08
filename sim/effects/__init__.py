"""The registry of hidden-physics effects: one module per effect in this package (diagnosis.md's vocabulary).

Each module defines `EFFECT` (sim/effects/base.py `Effect`): its config entry, its
canonical model term on the `Quantities`, its diagnosis parameters with their
plausible ranges, its report sentence and its proof case.  The simulator's
environment config (`sim.config.EnvironmentConfig`), the simulator's true
parameters (`sim.vehicle`), the diagnosis vocabulary (`sim.diagnosis.effects`)
and the concealed-flight generator's cases are all built from `REGISTRY`, so a
new effect is one new module here (plus its test), found by import.
"""
from __future__ import annotations

from sim.effects.base import Effect, Param, ProofCase, Quantities
from sim.registry import discover

_SKIP = {"base", "text", "discovered"}   # discovered.py: the vehicle's own discovered terms, not a vocabulary effect


def _discover() -> dict[str, Effect]:
    return discover(__name__, __path__, "EFFECT", Effect, _SKIP, order=lambda e: e.order)


REGISTRY: dict[str, Effect] = _discover()
EFFECT_NAMES = tuple(REGISTRY)


def apply_all(q: Quantities, values: dict[str, dict[str, float]]) -> Quantities:
    """q with each named effect's values applied, in registry order (a new object; q is kept)."""
    out = q.copy()
    for name, eff in REGISTRY.items():
        if name in values:
            eff.apply(values[name], out)
    return out


__all__ = ["REGISTRY", "EFFECT_NAMES", "Effect", "Param", "ProofCase", "Quantities", "apply_all"]
