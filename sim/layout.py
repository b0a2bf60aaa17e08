"""Named layouts of the flat float64 arrays the compiled core works on, and the state and parameter vectors.

The core (`sim/dynamics.py`, `sim/sensors.py`, the flight software) is compiled
with numba and takes plain float64 arrays, so the same code runs one vehicle in
the server loop and ten thousand in a Monte Carlo batch.  Each array is
declared once here or beside its code as a `Layout` (slot names, sizes, units);
the integer index constants the compiled code reads are generated from it
(`Layout.export`): slot `name` of size 1 becomes `NAME`, a block becomes the
index of its first slot, and the array's length is `N<SUFFIX>`.
"""
from __future__ import annotations

from dataclasses import dataclass

from sim.airframe import MAX_ROTORS, POLY_TERMS


@dataclass(frozen=True)
class Slot:
    name: str
    size: int
    offset: int
    doc: str


class Layout:
    """Slots of one flat array: `Layout("state", [("x", "m, W"), ("motor", MAX_ROTORS, "..."), ...])`."""

    def __init__(self, name: str, fields):
        self.name = name
        self.slots: dict[str, Slot] = {}
        i = 0
        for f in fields:
            key, size, doc = (f[0], 1, f[1]) if len(f) == 2 else f
            if key in self.slots:
                raise ValueError(f"layout {name}: slot '{key}' declared twice")
            self.slots[key] = Slot(key, int(size), i, doc)
            i += int(size)
        self.size = i

    def __getitem__(self, key: str) -> int:
        return self.slots[key].offset

    def names(self) -> list[str]:
        """One name per element: blocks as name1, name2, ... (for logs and tests)."""
        out = []
        for s in self.slots.values():
            out += [s.name] if s.size == 1 else [f"{s.name}{k + 1}" for k in range(s.size)]
        return out

    def export(self, namespace: dict, prefix: str = "", size_name: str | None = None) -> None:
        """Write PREFIX + NAME = offset for every slot, and the length as size_name, into namespace."""
        for s in self.slots.values():
            namespace[prefix + s.name.upper()] = s.offset
        if size_name:
            namespace[size_name] = self.size


ROTORS = "rotors"     # a slot size: one element per rotor of the vehicle (RotorLayout)


class RotorLayout:
    """A row whose size depends on the vehicle: blocks `("pwm", ROTORS, doc)` hold one element per rotor.

    `for_rotors(n)` is the plain `Layout` of a vehicle with n rotors (its `names()` are the row's columns:
    blocks as pwm1..pwmN).  For compiled code that serves every vehicle, `export` writes each slot's place
    as a pair (fixed, per_rotor): the slot's index for n rotors is fixed + per_rotor * n (`index`), so a
    writer names its slots and never counts positions.
    """

    def __init__(self, name: str, fields):
        self.name = name
        self.fields = [(f[0], 1, f[1]) if len(f) == 2 else tuple(f) for f in fields]
        self.places: dict[str, tuple[int, int]] = {}
        fixed = per = 0
        for key, size, _ in self.fields:
            if key in self.places:
                raise ValueError(f"layout {name}: slot '{key}' declared twice")
            self.places[key] = (fixed, per)
            if size == ROTORS:
                per += 1
            else:
                fixed += int(size)
        self.end = (fixed, per)              # the row's length: fixed + per * n

    def index(self, key: str, n_rotors: int) -> int:
        fixed, per = self.places[key]
        return fixed + per * n_rotors

    def size(self, n_rotors: int) -> int:
        return self.end[0] + self.end[1] * n_rotors

    def for_rotors(self, n_rotors: int) -> Layout:
        """The concrete layout for a vehicle of n_rotors rotors."""
        if not 1 <= n_rotors <= MAX_ROTORS:
            raise ValueError(f"layout {self.name}: {n_rotors} rotors (1..{MAX_ROTORS})")
        return Layout(f"{self.name}_{n_rotors}", [(k, n_rotors if s == ROTORS else s, d) for k, s, d in self.fields])

    def rotor_slots(self) -> list[str]:
        """The slots with one element per rotor (e.g. pwm, true_v)."""
        return [k for k, s, _ in self.fields if s == ROTORS]

    def export(self, namespace: dict, prefix: str = "", size_name: str | None = None) -> None:
        """Write PREFIX + NAME = (fixed, per_rotor) for every slot, and the row's length pair as size_name."""
        for key, place in self.places.items():
            namespace[prefix + key.upper()] = place
        if size_name:
            namespace[size_name] = self.end


# ----------------------------------------------------------------- state vector x
STATE = Layout("state", [
    ("x", "position in W (x North, y West, z Up), m; z = 0 is the floor"), ("y", "m"), ("z", "m"),
    ("vx", "velocity in W, m/s"), ("vy", "m/s"), ("vz", "m/s"),
    # thesis kinematics: q0, q1, q2 hold phi, theta, psi (rad), q3 unused
    ("q0", "attitude quaternion (w, x, y, z), body to world"), ("q1", ""), ("q2", ""), ("q3", ""),
    ("p", "body roll rate, rad/s"), ("q", "pitch rate, rad/s"), ("r", "yaw rate, rad/s"),
    ("v", MAX_ROTORS, "motor states: command above idle after the lag, native command unit"),
    ("e", "battery energy drawn, J"),
])
STATE.export(globals(), size_name="NX")
V1 = STATE["v"]          # first motor state (rotor i at V1 + i)

# ----------------------------------------------------------------- parameter vector p (the true vehicle)
PARAMS = Layout("params", [
    ("mass", "kg"), ("jxx", "kg m^2"), ("jyy", "kg m^2"), ("jzz", "kg m^2"), ("g", "m/s^2"),
    ("pwm_min", "command range, native unit"), ("pwm_max", ""), ("idle", "command at which thrust starts"),
    ("nrot", "number of rotors"),
    ("ge_radius", "ground effect R, m (0 = off)"), ("rotor_h", "rotor plane above the floor at z = 0, m"),
    ("drag_xy", "body drag, N per m/s"), ("drag_z", "N per m/s"),
    ("drag_h", "height above the CG at which the drag acts, m (its moment: r x F)"),
    ("cg_dx", "CG offset in B, m"), ("cg_dy", "m"),
    ("bat_exp", "thrust ~ (V/V_ref)^n; 0 = independent of voltage"),
    ("v_full", "V"), ("v_empty", "V"), ("v_ref", "V"), ("e_cap", "usable energy, J"),
    ("p_coeff", "electrical W per N^1.5 per rotor"), ("p_idle", "W"),
    ("kinematics", "0 quaternion, 1 thesis small-angle Euler"),
    ("rot_x", MAX_ROTORS, "rotor hub x in B, m"), ("rot_y", MAX_ROTORS, "rotor hub y in B, m"),
    ("rot_spin", MAX_ROTORS, "+1 counter-clockwise seen from above, -1 clockwise"),
    ("rot_w", MAX_ROTORS, "motor bandwidth, rad/s"),
    ("rot_gain", MAX_ROTORS, "thrust and torque multiplier (1 + d_i, motor_gain_mismatch)"),
    # aerodynamics outside the thesis model (all 0 = off): discovered terms of the vehicle file
    # (sim/effects/discovered.py) and the open-world proof's physics (environment.aero)
    ("rate_damp", 3, "moment per body rate, N m s/rad (signed: < 0 damps)"),
    ("flap_damp", 3, "moment per (body rate x total thrust), N m s/rad per N (signed)"),
    ("tv_drag", 3, "body force per (total thrust x body velocity), 1/(m/s) (signed)"),
    ("vel_drag_b", 3, "body force per body velocity, N s/m (signed)"),
    ("hub_drag", "each rotor's in-plane force -k F_i v_hub (hub velocity in B), 1/(m/s)"),
    ("thrust_c", MAX_ROTORS * POLY_TERMS, "thrust polynomial of rotor i at THRUST_C + POLY_TERMS i, N"),
    ("torque_c", MAX_ROTORS * POLY_TERMS, "torque polynomial, N m"),
])
PARAMS.export(globals(), size_name="NP")

KIN_QUATERNION = 0.0
KIN_THESIS = 1.0

# ----------------------------------------------------------------- integrators
EULER = 0
RK4 = 1
