"""Between the vocabulary's parameters and the simulator's configuration (the canonical models are the same).

`config_patch(effects)` turns {effect: {param: value}} into the nested patch of
a SimConfig through each registry effect's `to_patch` (`environment` for the
physics, `sensors` for the sensor effects), so the generator can hide an effect
in a flight and a replay can fly the fitted model through `sim.dynamics`
itself; `apply_effects` applies it.
"""
from __future__ import annotations

from sim.config import SimConfig, apply_overrides, merge_patch
from sim.effects import REGISTRY


def config_patch(effects: dict[str, dict[str, float]], cfg: SimConfig) -> dict:
    """Nested SimConfig patch for the given effects (values are the real vehicle's, diagnosis.md)."""
    out: dict = {}
    for name, p in effects.items():
        if name not in REGISTRY:
            raise KeyError(f"unknown effect '{name}'")
        # a fit that ends on a search bound can overshoot it by a rounding (z * scale + start): a drag of
        # -1e-18 N per m/s is the bound, not a config to refuse
        bounds = {q.name: (q.lo, q.hi) for q in REGISTRY[name].params(cfg)}
        p = {k: min(max(v, bounds[k][0]), bounds[k][1]) if k in bounds else v for k, v in p.items()}
        out = merge_patch(out, REGISTRY[name].to_patch(p, cfg))
    return out


def apply_effects(cfg: SimConfig, effects: dict[str, dict[str, float]], source: str = "effects") -> SimConfig:
    """A copy of cfg with the effects switched on (validated like any config)."""
    return apply_overrides(cfg, config_patch(effects, cfg), source)
