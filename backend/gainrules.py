"""Rules for gains in the vehicle's command unit, checked when gains are applied (REST, presets, missions).

`sim.control.gains` bounds every gain in SI units with declared Field limits.
Gains in "command units" (duty for the Qball-X4, PWM counts 0..65535 for the
Crazyflie) cannot carry a fixed bound: 0.05 is the Qball's whole command span
and a Crazyflie rounding error.  So they are bounded here by the flying
vehicle's command span S (pwm_max - idle): a gain per unit error (per m, rad,
rad/s, m s) at most SPAN_PER_UNIT * S, a limit at most S, and the LQR's
actuator weight r (1 / command unit^2) within R_SPAN2 when multiplied by S^2.
The shipped gains use at most 1 S per unit, 0.5 S for a limit and r S^2 of
25 (Qball) and 6926 (Crazyflie).  Last, the whole set is packed for the loop
(the LQR is designed there), so a set the design cannot use is refused too.
"""
from __future__ import annotations


import numpy as np

from sim.control.gains import GainsConfig, pack_gains

SPAN_PER_UNIT = 10.0
R_SPAN2 = (1e-3, 1e9)
PER_UNIT = ("cascade.inner_kp", "cascade.inner_ki", "cascade.inner_kd", "heading.kp", "heading.kd",
            "height.kp", "height.ki", "height.kd", "height.ki_takeoff", "height.ki_landing")
LIMITS = ("limits.climit", "cascade.inner_integrator_limit", "heading.limit", "height.integrator_limit")


def _err(loc: str, msg: str) -> dict:
    return {"loc": loc.split("."), "msg": msg, "type": "value_error"}


def command_unit_errors(g: GainsConfig, vehicle) -> list[dict]:
    """Errors (pydantic-style loc/msg entries) of the command-unit rules for this vehicle; [] if none."""
    span = float(vehicle.airframe.command_span)
    unit = vehicle.command_unit
    d = g.model_dump()
    errors = []
    for path in PER_UNIT + LIMITS:
        sec, key = path.split(".")
        v = float(d[sec][key])
        cap = span * (SPAN_PER_UNIT if path in PER_UNIT else 1.0)
        if not v <= cap:
            what = f"{SPAN_PER_UNIT:g} command spans per unit error" if path in PER_UNIT else "one command span"
            errors.append(_err(path, f"{v:g} exceeds {cap:g} {unit} ({what}; {vehicle.name} spans {span:g})"))
    r = float(g.inner_lqr.r)
    lo, hi = R_SPAN2
    if not lo <= r * span * span <= hi:
        errors.append(_err("inner_lqr.r", f"{r:g}: r times the command span squared ({r * span * span:.3g}) "
                                          f"must lie in [{lo:g}, {hi:g}] for {vehicle.name}"))
    if not errors:
        try:
            packed = pack_gains(g, vehicle)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as e:
            return [_err("inner_lqr", f"the LQR design fails with these weights: {e}".splitlines()[0])]
        if not np.all(np.isfinite(packed)):
            errors.append(_err("inner_lqr", "the LQR design gives non-finite gains with these weights"))
    return errors
