"""Motor gain mismatch: rotor i gives (1 + d_i) times its nominal thrust and torque (a damaged propeller, a weak motor)."""
from typing import Annotated

from pydantic import Field

from sim.airframe import MAX_ROTORS
from sim.effects.base import ROT, Effect, Param, ProofCase, per_rotor
from sim.effects.text import SIGNIFICANT_Z, listing, rotor, sig
from sim.schema import Strict


class Config(Strict):
    enabled: bool = False
    d: list[Annotated[float, Field(gt=-1)]] = Field(default_factory=lambda: [0.0] * 4, min_length=1,
                                                        max_length=MAX_ROTORS, description="per-rotor thrust change, one per rotor")


def params(cfg):
    return tuple(Param(f"d{i + 1}", 0.0, -0.8, 0.6, 0.03, plausible=(-0.5, 0.3)) for i in range(cfg.vehicle.n_rotors))


def apply(v, q):
    q.rotor_gain = q.rotor_gain * (1.0 + per_rotor("d", v))


def from_config(c, cfg):
    return {f"d{i + 1}": x for i, x in enumerate(c.d)}


def to_patch(v, cfg):
    return {"environment": {"motor_gain_mismatch": {"enabled": True, "d": list(per_rotor("d", v))}}}


def sentence(p, s, ctx):
    d, sd = list(per_rotor("d", p)), list(per_rotor("d", s))
    n = len(d)
    odd = [i for i in range(n) if abs(d[i]) > 0.01 and abs(d[i]) > SIGNIFICANT_Z * sd[i]]
    if not odd:
        odd = [int(max(range(n), key=lambda i: abs(d[i])))]
    parts = []
    for i in odd:
        others = [j for j in range(n) if j not in odd]
        ref = sum(1 + d[j] for j in others) / len(others) if others else 1.0
        rel = (1 + d[i]) / ref - 1
        word = "less" if rel < 0 else "more"
        vs = f"than {listing([f'rotor {j + 1}' for j in others])}" if others else "than nominal"
        parts.append(f"{rotor(ctx, i)} gives {abs(100 * rel):.0f} % {word} thrust {vs}")
    return (listing(parts) + f" (fitted d = {', '.join(f'{x:+.3f}' for x in d)}, ± {sig(max(sd))}); "
            "check that motor, its propeller (damage, balance, pitch) and its ESC calibration.")


EFFECT = Effect("motor_gain_mismatch", 50, "physics", __doc__.splitlines()[0], params, ("acc_z",) + ROT, (), apply,
                to_patch, sentence,
                ProofCase({"d1": 0.0, "d2": 0.0, "d3": -0.07, "d4": 0.0},       # rotor 3 gives 7 % less thrust
                          {"d1": 0.015, "d2": 0.015, "d3": 0.015, "d4": 0.015}), Config, from_config)
