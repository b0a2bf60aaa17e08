"""Idle offset: thrust starts at another command than the file's idle (ESC end points off)."""
from pydantic import Field

from sim.effects.base import ROT, Effect, Param, ProofCase
from sim.effects.text import pm
from sim.schema import Strict


IDLE_MIN = 0.0      # the lowest onset a command unit can have (commands are >= 0: VehicleConfig.pwm_min)


class Config(Strict):
    enabled: bool = False
    idle: float = Field(0.05, ge=IDLE_MIN, description="command at which thrust starts, the vehicle's command unit")


def params(cfg):
    v = cfg.vehicle
    span = v.pwm_max - v.pwm_min       # the Qball's 0.05 duty: idle within +-0.02, scale 0.001
    i0 = v.idle_command
    # never below a command of 0 (Config.idle >= 0): a Crazyflie's onset is its lowest command, 0, and a fit
    # that went below it would give the replay a configuration it refuses
    lo = max(i0 - 0.4 * span, IDLE_MIN)
    return (Param("idle", i0, lo, i0 + 0.4 * span, 0.02 * span,
                  plausible=(max(i0 - 0.2 * span, lo), i0 + 0.2 * span)),)


def apply(v, q):
    q.idle = float(v["idle"])


def from_config(c, cfg):
    return {"idle": c.idle}


def to_patch(v, cfg):
    return {"environment": {"idle_offset": {"enabled": True, "idle": v["idle"]}}}


def sentence(p, s, ctx):
    i0 = ctx["idle"]
    span = ctx.get("command_span") or 1.0
    return (f"thrust starts at command {pm(p['idle'], s['idle'], '{:.4g}')} instead of {i0:g} "
            f"({100 * (p['idle'] - i0) / span:+.2f} % of the command range, {ctx.get('command_unit', '')}): "
            "calibrate the ESC throttle end points.")


EFFECT = Effect("idle_offset", 100, "physics", __doc__.splitlines()[0], params, ("acc_z",) + ROT, (), apply,
                to_patch, sentence, ProofCase({"idle": 0.052}, {"idle": 0.0005}),     # ESC end points 40 us late
                Config, from_config)
