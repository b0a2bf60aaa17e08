"""What the Crazyflie's logged commands say about its rotation, band by band (evidence for EXPERIMENTS.md).

For each shared NanoBench flight, from the recording as `sim.readers` maps it (motors M1..M4 in the vehicle file's
geometry, Foerster's thrust curve through a first-order motor lag; gyro derivative by Savitzky-Golay):

* fast band (0.5-10 Hz, zero-phase band-pass of both sides): the motor time constant and the command delay (whole
  log rows) that fit the gyro's angular acceleration best (R^2), and the inertia that fit gives, x Foerster's;
* slow band (below 0.5 Hz): the standard deviation of the commands' roll/pitch angular acceleration against the
  measured one, and what is left after an in-sample least-squares fit on the body velocity (the drag's moment),
  then also on the total thrust, the battery voltage and the body acceleration;
* the first 3 s after take-off against the rest (the slow residual's mean magnitude after velocity).

    .venv/bin/python bench/crazyflie_slow_moment.py

A measurement, not a model: the numbers are in-sample fits per flight, for scale.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.signal import butter, lfilter, savgol_filter, sosfiltfilt

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim.config import CONFIG_DIR, load_vehicle  # noqa: E402
from sim.readers import read_recording  # noqa: E402
from sim.rotation import rotmat_from_quat, quat_from_euler  # noqa: E402

CF = CONFIG_DIR / "vehicle" / "crazyflie21.yaml"
NANOBENCH = ROOT.parent / "shared" / "data" / "real" / "nanobench"
FLIGHTS = ("B2_circle_slow_rep1", "B2_circle_slow_rep2", "B2_circle_slow_rep3", "B3_figure8_medium_rep1",
           "B5_helix_rep1")
AIRBORNE_M = 0.3            # above the floor
EDGE_S = 1.0                # dropped at both ends of the airborne span (take-off and landing)
SLOW_HZ, FAST_HZ = 0.5, (0.5, 10.0)
SG_ROWS = 11                # 0.1 s Savitzky-Golay derivative, as the diagnosis' imu_window_s
TAUS_S = (0.03, 0.045, 0.065, 0.08)
DELAYS = (0, 1, 2)          # log rows (10 ms)
TAKEOFF_S = 3.0


def _lag(u, tau, dt):
    a = np.exp(-dt / tau)
    y, _ = lfilter([0.0, 1.0 - a], [1.0, -a], u, zi=[u[0]])
    y[0] = u[0]
    return y


def _flight(name, veh):
    rec = read_recording(NANOBENCH / f"{name}.csv.gz", veh)
    t = np.asarray(rec["t"], float)
    dt = float(np.median(np.diff(t)))
    U = np.column_stack([np.asarray(rec[f"pwm{i}"], float) for i in range(1, 5)])
    g = np.column_stack([np.asarray(rec[f"gyro_{a}"], float) for a in "xyz"])
    wdot = savgol_filter(g, SG_ROWS, 2, deriv=1, delta=dt, axis=0)
    ang = np.column_stack([np.asarray(rec[f"mocap_{a}"], float) for a in ("roll", "pitch", "yaw")])
    R = np.array([rotmat_from_quat(*quat_from_euler(*a)) for a in ang])
    vW = np.column_stack([np.asarray(rec[f"vicon_v{a}"], float) for a in "xyz"])
    vB = np.einsum("nji,nj->ni", R, vW)
    air = np.flatnonzero(np.asarray(rec["mocap_z"], float) > AIRBORNE_M)
    e = int(EDGE_S / dt)
    return dict(t=t, dt=dt, U=U, wdot=wdot, vB=vB, V=np.asarray(rec["battery_v"], float),
                s=slice(air[0] + e, air[-1] - e), air0=air[0])


def _moments(F, af):
    pos = af.position_m
    return np.column_stack([(F * pos[:, 1]).sum(1), -(F * pos[:, 0]).sum(1)])


def main() -> int:
    if not NANOBENCH.is_dir():
        print(f"real flights not found at {NANOBENCH}", file=sys.stderr)
        return 2
    veh = load_vehicle(CF)
    af = veh.airframe
    J = np.array([veh.jxx_kgm2, veh.jyy_kgm2])
    poly = af.thrust_poly[0]
    for name in FLIGHTS:
        f = _flight(name, veh)
        dt, s = f["dt"], f["s"]
        sos_b = butter(2, [FAST_HZ[0] * 2 * dt, FAST_HZ[1] * 2 * dt], "band", output="sos")
        sos_l = butter(2, SLOW_HZ * 2 * dt, "low", output="sos")
        thrust = lambda u: sum(c * u ** k for k, c in enumerate(poly))     # noqa: E731
        best, undelayed = None, 0.0
        for tau in TAUS_S:
            for d in DELAYS:
                U = np.vstack([np.repeat(f["U"][:1], d, 0), f["U"][:len(f["U"]) - d]]) if d else f["U"]
                M = _moments(thrust(np.column_stack([_lag(U[:, i], tau, dt) for i in range(4)])), af)
                x = sosfiltfilt(sos_b, M, axis=0)[s]
                y = sosfiltfilt(sos_b, f["wdot"][:, :2], axis=0)[s]
                gain = (x * y).sum(0) / (x * x).sum(0)            # rad/s^2 per N m = 1 / (inertia / thrust scale)
                r2 = 1.0 - ((y - gain * x) ** 2).sum() / (y ** 2).sum()
                if d == 0:
                    undelayed = max(undelayed, r2)
                if best is None or r2 > best[0]:
                    best = (r2, tau, d, gain, M)
        r2, tau, d, gain, M = best
        # the thrust scale of the specific force (the gauge): the inertia the fast band gives is gain^-1 x scale
        scale = 0.53
        jx = scale / gain / J
        A = M * scale / (J * jx)                                # the commands' angular acceleration, that inertia
        lo = lambda z: sosfiltfilt(sos_l, z, axis=0)[s]       # noqa: E731
        res = lo(A - f["wdot"][:, :2])
        T = thrust(f["U"]).sum(1)
        aB = np.gradient(f["vB"], dt, axis=0)
        out = [f"{name:24s} fast: tau {1000 * tau:.0f} ms, delay {10 * d} ms, R^2 {r2:.2f}, J x Foerster "
               f"{jx[0]:.2f}/{jx[1]:.2f} (thrust scale {scale}); best R^2 without a delay {undelayed:.2f}"]
        after_v = []
        for ax, vi, lab in ((0, 1, "roll"), (1, 0, "pitch")):
            y = res[:, ax]
            one = np.ones(len(y))

            def left(*cols):
                X = np.column_stack([one] + [lo(c) for c in cols])
                cf, *_ = np.linalg.lstsq(X, y, rcond=None)
                return y - X @ cf
            after_v.append(left(f["vB"][:, vi]))
            out.append(f"    {lab}: slow std commands {lo(A[:, ax]).std():.2f}, measured "
                       f"{lo(f['wdot'][:, ax]).std():.2f}; after velocity {after_v[-1].std():.2f}, "
                       f"+ thrust, voltage, acceleration {left(f['vB'][:, vi], T, f['V'], aB[:, vi]).std():.2f} rad/s^2")
        tt = f["t"][s] - f["t"][f["air0"]]
        early = tt < TAKEOFF_S
        mag = np.hypot(*after_v)
        out.append(f"    slow residual magnitude: first {TAKEOFF_S:g} s after take-off {mag[early].mean():.2f}, "
                   f"later {mag[~early].mean():.2f} rad/s^2")
        print("\n".join(out), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
