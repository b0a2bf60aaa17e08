"""What one hidden-physics effect declares, and the model quantities every effect acts on.

The canonical model of the vehicle (diagnosis.md: the simulator's physics and the
diagnosis' residual model are the same formulas) reads a small set of named
`Quantities`: mass, inertia, per-rotor thrust multiplier and motor bandwidth,
thrust onset (idle), ground-effect radius, drag, a steady force, CG offset,
battery exponent, and the sensors' delay, height scale and biases.  An effect
is a rule that changes some of them from its parameters (`Effect.apply`); the
simulator applies the effects switched on in the config to the nominal
quantities (sim/vehicle.py), the diagnosis applies every effect of the
vocabulary with the fitted parameters (sim/diagnosis/model.py).  So the two can
never disagree on what an effect does.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np


class ConfigLike(Protocol):
    """What an effect reads of a simulator config (sim/config.py `SimConfig` is one): the vehicle and sensors.

    Declared here, not imported from sim.config, because sim.config builds its environment from this
    package's registry: the effects sit below the config.
    """

    vehicle: Any
    sensors: Any

# residual channels (sim/diagnosis/model.py): physics (equation error) and consistency (sensor against sensor)
PHYSICS = ("acc_x", "acc_y", "acc_z", "ang_acc_x", "ang_acc_y", "ang_acc_z")
CONSISTENCY = ("gyro_vs_mocap_x", "gyro_vs_mocap_y", "gyro_vs_mocap_z",
               "acc_vs_mocap_x", "acc_vs_mocap_y", "acc_vs_mocap_z", "mocap_z_vs_sonar")
CHANNELS = PHYSICS + CONSISTENCY
ROT = ("ang_acc_x", "ang_acc_y", "ang_acc_z")
GYRO_C = ("gyro_vs_mocap_x", "gyro_vs_mocap_y", "gyro_vs_mocap_z")
ACC_C = ("acc_vs_mocap_x", "acc_vs_mocap_y", "acc_vs_mocap_z")
ACC_P = ("acc_x", "acc_y", "acc_z")
NEEDS = ("mocap", "consistency", "battery", "sonar")   # inputs an effect cannot be tested without


@dataclass(frozen=True)
class Param:
    """One parameter of an effect, as the real vehicle's value (not a difference from nominal)."""

    name: str
    nominal: float
    lo: float                      # search bounds of the fit
    hi: float
    scale: float                   # typical size of a change; the fit's unit
    start: float | None = None     # where the nominal is a poor start (e.g. zero gradient)
    plausible: tuple[float, float] | None = None   # what a real vehicle can have; default (lo, hi)

    @property
    def plausible_range(self) -> tuple[float, float]:
        return self.plausible if self.plausible is not None else (self.lo, self.hi)


@dataclass(frozen=True)
class ProofCase:
    """The effect hidden in the concealed-flight generator's routine mission (sim/diagnosis/generate.py)."""

    values: dict[str, float]
    tolerance: dict[str, float]            # accepted |true - estimated| per parameter, same units
    extras: dict[str, float] = field(default_factory=dict)   # generator-only settings (e.g. wind gusts)
    battery_start_v: float | None = None


class Quantities:
    """The canonical model's effect-dependent quantities (SI units; per-rotor arrays in rotor order)."""

    __slots__ = ("mass_kg", "inertia_kgm2", "rotor_gain", "rotor_bandwidth_rad_s", "idle", "ge_radius_m",
                 "drag_xy", "drag_z", "force_xy_n", "cg_xy_m", "battery_exponent", "mocap_delay_s",
                 "mocap_scale", "mocap_offset_m", "gyro_bias_rad_s", "accel_bias_m_s2",
                 "rate_damp", "flap_damp", "tv_drag", "vel_drag_b")

    @classmethod
    def nominal(cls, cfg: ConfigLike) -> "Quantities":
        """The vehicle file and sensor config as they are: every effect off."""
        v, s = cfg.vehicle, cfg.sensors
        q = cls()
        q.mass_kg = v.mass_kg
        q.inertia_kgm2 = np.array([v.jxx_kgm2, v.jyy_kgm2, v.jzz_kgm2])
        q.rotor_gain = np.ones(v.n_rotors)
        q.rotor_bandwidth_rad_s = np.array(v.airframe.bandwidth_rad_s, float)
        q.idle = v.idle_command
        q.ge_radius_m = 0.0
        q.drag_xy, q.drag_z = v.drag_xy_n_per_m_s, v.drag_z_n_per_m_s
        q.force_xy_n = np.zeros(2)
        q.cg_xy_m = np.zeros(2)
        q.battery_exponent = 0.0
        q.mocap_delay_s = s.mocap.latency_s
        q.mocap_scale, q.mocap_offset_m = s.mocap.height_scale, s.mocap.height_offset_m
        q.gyro_bias_rad_s = np.array(s.imu.gyro_bias_rad_s, float)
        q.accel_bias_m_s2 = np.array(s.imu.accel_bias_m_s2, float)
        # aerodynamic terms the thesis model lacks: the vehicle file's discovered ones (sim/effects/discovered.py)
        q.rate_damp, q.flap_damp, q.tv_drag, q.vel_drag_b = (np.zeros(3) for _ in range(4))
        from sim.effects.discovered import apply_vehicle
        apply_vehicle(v.discovered, q, v.mass_kg)
        return q

    def copy(self) -> "Quantities":
        q = Quantities()
        for k in self.__slots__:
            v = getattr(self, k)
            setattr(q, k, v.copy() if isinstance(v, np.ndarray) else v)
        return q


@dataclass(frozen=True)
class Effect:
    """One effect: its config, its model term, its diagnosis parameters, its sentence and its proof case.

    config:      the environment entry that switches it on in the simulator (physics effects); sensor effects
                 are the sensor config's own fields (`to_patch` writes them) and have none.
    params:      cfg -> the diagnosis parameters with nominal values from the vehicle (per-rotor ones per rotor).
    apply:       (values, Quantities) -> None: the canonical model term, for the simulator and the diagnosis.
    from_config: (config entry, cfg) -> values: the simulator's side (what the enabled entry means).
    to_patch:    (values, cfg) -> nested SimConfig patch that switches it on with these values.
    sentence:    (fitted values, their std, context) -> what it means on the vehicle and what to check.
    """

    name: str
    order: int                     # position in the vocabulary and the joint parameter vector
    kind: str                      # "physics" | "sensor"
    description: str
    params: Callable
    channels: tuple[str, ...]
    needs: tuple[str, ...]
    apply: Callable
    to_patch: Callable
    sentence: Callable
    proof: ProofCase
    config: type | None = None
    from_config: Callable | None = None

    def __post_init__(self):
        problems = [c for c in self.channels if c not in CHANNELS] + [n for n in self.needs if n not in NEEDS]
        if problems or self.kind not in ("physics", "sensor") or (self.config is None) != (self.from_config is None):
            raise ValueError(f"effect {self.name}: incomplete or inconsistent declaration ({problems or self.kind})")


def per_rotor(prefix: str, values: dict) -> np.ndarray:
    """d1..dN (or omega1..omegaN) of a values dict, in rotor order."""
    keys = sorted((k for k in values if k.startswith(prefix) and k[len(prefix):].isdigit()),
                  key=lambda k: int(k[len(prefix):]))
    return np.array([values[k] for k in keys], float)
