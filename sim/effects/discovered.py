"""Discovered terms: physics the vocabulary lacks, named by the discovery stage and written into the vehicle file.

`qball calibrate` runs the discovery stage (sim/diagnosis/discovery.py) on the
vocabulary's held-out residual; a term that survives held-out validation and
plausibility is written to the vehicle file's `discovered` list as
{signal, feature, coefficient} in the residual's units (e.g. ang_acc_x per
rate_x: 1/s).  This module is the one place that turns such an entry into model
physics: it reads the list from the vehicle config and sets the canonical
model's aerodynamic quantities (sim/effects/base.py `Quantities`), which the
simulator (sim/vehicle.py -> sim/dynamics.py) and the diagnosis' residual model
(sim/diagnosis/model.py) both read, so `qball sim --vehicle` flies with what
`qball calibrate` found and a diagnosis against that vehicle starts from it.

Not a vocabulary effect (it has nothing for the forward selection to fit; the
registry's discovery skips it): its values are the vehicle's own, like its mass.

Forms with a simulator model (signal, feature) -> quantity:
  ang_acc_a, rate_a                -> rate_damp[a]  = coefficient * J_a       (N m s/rad)
  ang_acc_a, rate_a*thrust_total   -> flap_damp[a]  = coefficient * J_a       (N m s/rad per N)
  acc_a,     thrust_total*vel_ba   -> tv_drag[a]    = coefficient * m         (per m/s)
  acc_a,     vel_ba                -> vel_drag_b[a] = coefficient * m         (N s/m)
Sensor lags go to the sensors file (imu.gyro_lowpass_s / accel_lowpass_s), not here.
"""
from __future__ import annotations

from pydantic import Field, model_validator

from sim.schema import Strict

AXES = "xyz"
FORMS = {   # (signal prefix, feature template) -> (Quantities slot, scaled by inertia or mass)
    ("ang_acc_", "rate_{a}"): ("rate_damp", "inertia"),
    ("ang_acc_", "rate_{a}*thrust_total"): ("flap_damp", "inertia"),
    ("acc_", "thrust_total*vel_b{a}"): ("tv_drag", "mass"),
    ("acc_", "vel_b{a}"): ("vel_drag_b", "mass"),
}


def form_of(signal: str, feature: str) -> tuple[str, str, int] | None:
    """(slot, scale, axis) of a term the simulator can fly, or None."""
    for (prefix, tmpl), (slot, scale) in FORMS.items():
        if signal.startswith(prefix) and signal[len(prefix):] in AXES:
            a = signal[len(prefix):]
            if feature == tmpl.format(a=a):
                return slot, scale, AXES.index(a)
    return None


def supported() -> str:
    return "; ".join(f"{p}a with {t.format(a='a')}" for p, t in FORMS)


class DiscoveredTerm(Strict):
    """One discovered term of the vehicle (diagnosis.md `discovered`, kind term)."""

    signal: str = Field(description="the residual signal it explains, e.g. ang_acc_x")
    feature: str = Field(description="the feature, e.g. rate_x")
    coefficient: float = Field(description="signal units per feature unit")
    std: float = Field(0.0, ge=0)
    physics: str = ""

    @model_validator(mode="after")
    def _flyable(self):
        if form_of(self.signal, self.feature) is None:
            raise ValueError(f"feature '{self.feature}' on signal '{self.signal}' has no simulator model "
                             f"(supported: {supported()})")
        return self


def apply_vehicle(terms, q, mass_kg: float) -> None:
    """Add the vehicle file's discovered terms to the model quantities q (in place)."""
    for t in terms:
        slot, scale, i = form_of(t.signal, t.feature)
        arr = getattr(q, slot).copy()
        arr[i] += t.coefficient * (q.inertia_kgm2[i] if scale == "inertia" else mass_kg)
        setattr(q, slot, arr)
