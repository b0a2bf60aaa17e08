"""The C reference of one RK4 plant step (bench/rk4_ref.c): built at run time, called through ctypes.

    lib = build()            # None (and the reason in `build.reason`) where no C compiler exists
    lib.step(x, u, f, p, dt) # one RK4 step of x in place, as sim.dynamics.step_ws(..., RK4, ws)
    lib.run(x, u, f, p, dt, n)

The layout indices come from sim/layout.py (one -D flag per slot), so the C file never repeats them.
Compiled with the system compiler (`cc`, or $CC) at -O3 -shared -fPIC -ffp-contract=off into a
temporary folder.  A yardstick for bench/bench_sim.py and tests/test_rk4_reference.py, not a part of
the simulator.
"""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from sim import layout as L
from sim.airframe import MAX_ROTORS, POLY_TERMS

SOURCE = Path(__file__).resolve().parent / "rk4_ref.c"
CFLAGS = ["-O3", "-shared", "-fPIC", "-ffp-contract=off"]

_dbl = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")


def _defines() -> list[str]:
    names: dict[str, int] = {}
    L.STATE.export(names, size_name="NX")
    L.PARAMS.export(names, size_name="NP")
    names["V1"] = L.V1
    return [f"-DL_{k}={v}" for k, v in sorted(names.items())] + [
        f"-DMAX_ROTORS={MAX_ROTORS}", f"-DPOLY_TERMS={POLY_TERMS}"]


class Reference:
    """The compiled library: `step` and `run` on float64 arrays of the simulator's layouts."""

    def __init__(self, path: Path):
        self._lib = ctypes.CDLL(str(path))
        self._lib.rk4_step.argtypes = [_dbl, _dbl, _dbl, _dbl, ctypes.c_double]
        self._lib.rk4_step.restype = None
        self._lib.rk4_run.argtypes = [_dbl, _dbl, _dbl, _dbl, ctypes.c_double, ctypes.c_long]
        self._lib.rk4_run.restype = None
        self._lib.rk4_derivatives.argtypes = [_dbl, _dbl, _dbl, _dbl, _dbl]
        self._lib.rk4_derivatives.restype = None

    @staticmethod
    def _check(x, u, f, p):
        if x.shape != (L.NX,) or p.shape != (L.NP,) or f.shape != (3,) or u.shape[0] < int(p[L.NROT]):
            raise ValueError(f"shapes x {x.shape} (want ({L.NX},)), u {u.shape}, f {f.shape}, p {p.shape}")

    def step(self, x, u, f, p, dt):
        """One RK4 step of x in place (x float64 C-contiguous)."""
        self._check(x, u, f, p)
        self._lib.rk4_step(x, u, f, p, float(dt))

    def run(self, x, u, f, p, dt, n_steps):
        """n_steps RK4 steps of x in place, inputs held (the loop is in C)."""
        self._check(x, u, f, p)
        self._lib.rk4_run(x, u, f, p, float(dt), int(n_steps))

    def derivatives(self, x, u, f, p):
        """dx/dt (a new array), as sim.dynamics.derivatives."""
        self._check(x, u, f, p)
        xd = np.zeros(L.NX)
        self._lib.rk4_derivatives(x, u, f, p, xd)
        return xd


def compiler() -> str | None:
    """The system C compiler ($CC, else cc, gcc or clang), or None."""
    for c in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if c and shutil.which(c):
            return shutil.which(c)
    return None


def build() -> Reference | None:
    """Compile rk4_ref.c into a temporary folder and load it; None, with `build.reason`, if that cannot be done."""
    cc = compiler()
    if cc is None:
        build.reason = "no C compiler found (tried $CC, cc, gcc, clang)"
        return None
    tmp = Path(tempfile.mkdtemp(prefix="qball-rk4ref-"))
    out = tmp / "rk4_ref.so"
    r = subprocess.run([cc, *CFLAGS, *_defines(), "-o", str(out), str(SOURCE), "-lm"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        build.reason = f"{cc} failed on {SOURCE.name}: {r.stderr.strip()[:400]}"
        return None
    ref = Reference(out)          # the loaded library stays mapped; its file may go
    shutil.rmtree(tmp, ignore_errors=True)
    return ref


build.reason = ""


def cases(p: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """(name, x, u, f_ext, p) states on which the reference and the numba step are compared.

    Hover, tilted and moving, spinning, and every aerodynamic term of the parameter vector switched on
    (drag moment, rate and flapping damping, thrust-velocity drag, body drag, hub drag, ground effect,
    battery sag, CG offset, wind), in both kinematics (quaternion, the thesis' Euler); one on the floor.
    """
    from sim.vehicle import initial_state
    hover_v = p[L.MASS] * p[L.G] / (int(p[L.NROT]) * p[L.THRUST_C + 1])     # linear-thrust hover motor state
    u_hover = np.full(MAX_ROTORS, p[L.PWM_MIN] + hover_v)
    u_mixed = u_hover + np.array([0.004, -0.003, 0.002, -0.001, 0, 0, 0, 0])
    zero = np.zeros(3)
    wind = np.array([0.3, -0.2, 0.05])
    aero = p.copy()
    aero[L.DRAG_XY], aero[L.DRAG_Z], aero[L.DRAG_H] = 0.25, 0.4, 0.05
    aero[L.GE_RADIUS], aero[L.ROTOR_H] = 0.2, 0.1
    aero[L.CG_DX], aero[L.CG_DY] = 0.004, -0.003
    aero[L.BAT_EXP], aero[L.E_CAP] = 1.3, 40000.0
    aero[L.V_FULL], aero[L.V_EMPTY], aero[L.V_REF] = 12.6, 10.5, 12.0
    aero[L.P_COEFF], aero[L.P_IDLE] = 8.0, 3.0
    aero[L.RATE_DAMP:L.RATE_DAMP + 3] = (-2e-3, -2.5e-3, -1e-3)
    aero[L.FLAP_DAMP:L.FLAP_DAMP + 3] = (-1e-4, -1.2e-4, -0.5e-4)
    aero[L.TV_DRAG:L.TV_DRAG + 3] = (-0.01, -0.012, -0.003)
    aero[L.VEL_DRAG_B:L.VEL_DRAG_B + 3] = (-0.05, -0.06, -0.02)
    aero[L.HUB_DRAG] = 0.008
    out = []
    for kin, name in ((L.KIN_QUATERNION, "quaternion"), (L.KIN_THESIS, "thesis Euler")):
        pk, ak = p.copy(), aero.copy()
        pk[L.KINEMATICS] = ak[L.KINEMATICS] = kin
        out += [
            (f"hover, {name}", initial_state(pk, position=(0, 0, 1.0), motors=hover_v), u_hover, zero, pk),
            (f"tilted and moving, {name}",
             initial_state(pk, position=(0.5, -0.2, 1.5), euler=(0.3, -0.2, 1.0), velocity=(1.0, -0.5, 0.3),
                           motors=hover_v), u_mixed, zero, pk),
            (f"spinning, {name}",
             initial_state(pk, position=(0, 0, 2.0), euler=(0.1, 0.05, -2.0), rates=(2.0, -1.5, 4.0),
                           motors=hover_v), u_mixed, zero, pk),
            (f"every aero term on, wind, {name}",
             initial_state(ak, position=(0.1, 0.2, 0.15), euler=(0.2, -0.25, 0.7), velocity=(1.5, 0.8, -0.4),
                           rates=(1.0, -0.7, 2.5), motors=hover_v), u_mixed, wind, ak),
        ]
    pq = p.copy()
    pq[L.KINEMATICS] = L.KIN_QUATERNION
    out.append(("landing on the floor, quaternion",
                initial_state(pq, position=(0, 0, 0.001), euler=(0.1, 0.0, 0.5), velocity=(0.2, 0, -0.5),
                              motors=0.0), np.full(MAX_ROTORS, p[L.PWM_MIN]), zero, pq))
    return out


def max_relative_difference(ref: Reference, x, u, f, p, dt: float, n_steps: int) -> float:
    """Largest |x_C - x_numba| / max(|x_numba|, 1) over the states after each of n_steps RK4 steps."""
    from sim.dynamics import step_ws
    xc, xn = x.copy(), x.copy()
    ws = np.empty((5, L.NX))
    worst = 0.0
    for _ in range(n_steps):
        ref.step(xc, u, f, p, dt)
        step_ws(xn, u, f, p, dt, L.RK4, ws)
        if not (np.all(np.isfinite(xc)) and np.all(np.isfinite(xn))):
            return float("inf")
        worst = max(worst, float(np.max(np.abs(xc - xn) / np.maximum(np.abs(xn), 1.0))))
    return worst
