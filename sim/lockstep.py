"""A lockstep batch: many closed-loop vehicles stepped together in one compiled call.

Each vehicle is a `Flight` (its own configs, gains, effects, waypoints, seed);
the lockstep batch stacks the arrays of all of them into (N, ...) arrays and runs, in
compiled code, every vehicle's ticks with exactly `sim.flight.tick` on views of
its rows.  Noise comes from each vehicle's own generator inside the loop
(`sim.sensors.draw_noise`, the stream `Flight` draws), so vehicle i flies
the flight it would fly alone.  Instead of keeping every log row the loop
accumulates on-line metrics per vehicle (`LOCKSTEP_METRICS`) from the log row it
has just written, and keeps a decimated log only for the vehicles asked.  A
vehicle that has landed or aborted and rests on the floor stops: nothing of it
changes but time and the idle drain of its battery, and it costs no more ticks.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.typed import List

from sim import layout as L
from sim.dynamics import GROUND_EPS_M, battery_voltage
from sim import sensors as S
from sim.flight import TICK_WS, Flight, tick
from sim.guidance import waypoints as W
from sim.layout import Layout
from sim.sensors import NNOISE, draw_noise

NOISE_BLOCK = 256    # noise rows drawn at once per vehicle (37 kB: stays in cache with the vehicle's arrays)
_R22 = TICK_WS["rot"] + 8        # cos of the tilt: R[2, 2] of the tick's body-to-world rotation (row-major)

# per-vehicle on-line metrics (compiled accumulators); cross-track as sim/scenario.py mission_metrics computes it:
# from the first row with the vehicle hovering at a waypoint (all rows if it never does), while flying (state <= 4)
LOCKSTEP_METRICS = Layout("lockstep_metrics", [
    ("ticks", "ticks flown"), ("stopped", "1: landed or aborted and resting on the floor"),
    ("reached", "1 once a waypoint was reached (fsm state >= 3)"),
    ("ct_max_all", "max cross-track error over every flying row, m"), ("ct_sq_all", "sum of squares, m^2"),
    ("ct_n_all", "rows"),
    ("ct_max", "the same from the first waypoint reached on, m"), ("ct_sq", "m^2"), ("ct_n", "rows"),
    ("min_cos_tilt", "smallest cosine of the true tilt from vertical with the motors running"),
    ("max_height", "largest true height, m"),
    ("e0", "battery energy drawn at the start, J"),
])
LOCKSTEP_METRICS.export(globals(), prefix="_", size_name="_NMET")

@njit(cache=True, error_model="numpy")
def _cross_track(px, py, path, n):
    """Distance (m) of (px, py) from the polyline path[:n] (n >= 2, no zero-length segment)."""
    best = math.inf
    for s in range(n - 1):
        ax, ay = path[s, 0], path[s, 1]
        abx, aby = path[s + 1, 0] - ax, path[s + 1, 1] - ay
        u = ((px - ax) * abx + (py - ay) * aby) / (abx * abx + aby * aby)
        u = min(max(u, 0.0), 1.0)
        dx, dy = px - (ax + u * abx), py - (ay + u * aby)
        best = min(best, math.sqrt(dx * dx + dy * dy))
    return best


@njit(cache=True, error_model="numpy")
def _accumulate(st, wp, t, cos_tilt, px, py, z0, acc, arrival, path, npath):
    """Fold the tick just run into the vehicle's metrics (LOCKSTEP_METRICS) and waypoint arrival times.

    The values its log row would hold (scalars: cheaper to pass than the arrays): the state machine's
    state and waypoint after it, its time t, the cosine of the true tilt at its start, the motion-capture
    x, y it sampled and z0, the true height it started at.
    """
    if st == W.ST_HOVER:
        k = int(wp)
        if math.isnan(arrival[k]):
            arrival[k] = t
    if st >= W.ST_HOVER:
        acc[_REACHED] = 1.0
    if W.ST_TAKEOFF <= st <= W.ST_LANDING:
        acc[_MIN_COS_TILT] = min(acc[_MIN_COS_TILT], cos_tilt)
    acc[_MAX_HEIGHT] = max(acc[_MAX_HEIGHT], z0)
    if npath >= 2 and st <= W.ST_CONT_HOVER and not (math.isnan(px) or math.isnan(py)):
        d = _cross_track(px, py, path, npath)
        acc[_CT_MAX_ALL] = max(acc[_CT_MAX_ALL], d)
        acc[_CT_SQ_ALL] += d * d
        acc[_CT_N_ALL] += 1.0
        if acc[_REACHED] > 0.0:
            acc[_CT_MAX] = max(acc[_CT_MAX], d)
            acc[_CT_SQ] += d * d
            acc[_CT_N] += 1.0


@njit(cache=True, error_model="numpy")
def _resting(x):
    """At rest on the floor (asked of a vehicle landed or aborted: its motors are off for good)."""
    if x[L.Z] > GROUND_EPS_M:
        return False
    for k in (L.VX, L.VY, L.VZ, L.P, L.Q, L.R):
        if x[k] != 0.0:
            return False
    return True


@njit(cache=True, error_model="numpy")
def run_lockstep(plant, sensor, world, fsw, nwp, gens, dt, method, n_ticks, events, n_events, next_event,
              paths, n_path, acc, arrival, log_every, log_slot, logs, log_n, no_row, noise, n_run):
    """Up to n_run more ticks of every vehicle that has not finished (n_ticks) or stopped (resting).

    The stacked arrays: plant (X, P, WS, RK), sensor (SP, HIST, SS, Y), world (WIND, GUST),
    fsw (G, M, FP, FM, WPS, INP, U), one row (or (N, ...) block) per vehicle; WPS[i, :nwp[i]] are its
    waypoints.  gens: each vehicle's noise generator.  events (N, E, 3): operator inputs as rows
    (tick, input slot, value), applied before that tick, n_events[i] of them, next_event[i] the next one.
    paths (N, K, 2) / n_path: the commanded ground path of the cross-track metric (n_path < 2: none).
    acc (N, LOCKSTEP_METRICS), arrival (N, max waypoints): the metrics.  log_every[i] > 0 keeps every k-th log
    row of vehicle i in logs[log_slot[i]] (log_n rows so far); the other ticks write none (no_row, empty).
    noise (B, NNOISE): scratch for a block of noise rows.
    """
    X, P, WS, RK = plant
    SP, HIST, SS, Y = sensor
    WIND, GUST = world
    G, M, FP, FM, WPS, INP, U = fsw
    for i in range(X.shape[0]):
        if acc[i, _STOPPED] > 0.0 or acc[i, _TICKS] >= n_ticks[i]:
            continue
        x, ws, y, fm, inp, a, arr = X[i], WS[i], Y[i], FM[i], INP[i], acc[i], arrival[i]
        pl = (x, P[i], ws, RK[i])
        se = (SP[i], HIST[i], SS[i], y)
        wo = (WIND[i], GUST[i])
        fs = (G[i], M[i], FP[i], fm, WPS[i, :nwp[i]], inp, U[i])
        gen, path, npath, dti, mi, every = gens[i], paths[i], n_path[i], dt[i], method[i], log_every[i]
        k = int(a[_TICKS])
        end = min(n_ticks[i], k + n_run)
        while k < end and a[_STOPPED] == 0.0:
            # the noise of the next block of ticks at once (the rows of this vehicle's stream, in order)
            rows = noise[:min(noise.shape[0], end - k)]
            draw_noise(gen, rows)
            for r in range(rows.shape[0]):
                while next_event[i] < n_events[i] and events[i, next_event[i], 0] <= k:
                    inp[int(events[i, next_event[i], 1])] = events[i, next_event[i], 2]
                    next_event[i] += 1
                z0 = x[L.Z]
                if every > 0 and k % every == 0:
                    tick(pl, se, wo, fs, rows[r], logs[log_slot[i], log_n[i]], dti, mi)
                    log_n[i] += 1
                else:
                    tick(pl, se, wo, fs, rows[r], no_row, dti, mi)
                st = fm[W.FM_STATE]
                _accumulate(st, fm[W.FM_WP], fm[W.FM_T] - dti, ws[_R22], y[S.MOCAP_X], y[S.MOCAP_Y], z0,
                            a, arr, path, npath)
                k += 1
                a[_TICKS] = k
                if (st == W.ST_LANDED or st == W.ST_ABORTED) and _resting(x):
                    a[_STOPPED] = 1.0     # the rows drawn for the rest of the block are never needed
                    break


def _stack(arrays: list[np.ndarray]) -> np.ndarray:
    """(N, ...) from same-shaped arrays; shorter leading axes padded with zeros (waypoints, pose history)."""
    n0 = max(a.shape[0] for a in arrays)
    out = np.zeros((len(arrays), n0) + arrays[0].shape[1:])
    for i, a in enumerate(arrays):
        out[i, :a.shape[0]] = a
    return out


class Lockstep:
    """N vehicles (each a fresh, unflown `Flight`) flown together; see the module doc.

    n_ticks[i]: ticks vehicle i flies at most.  events[i]: (tick, input name, value) operator inputs
    (`Flight.set_input` names) applied before that tick.  paths[i]: the commanded ground path (k, 2) in W, m,
    for the cross-track metric (None: no metric).  log_every[i] > 0 keeps every k-th log row of vehicle i.
    """

    def __init__(self, flights: list[Flight], n_ticks, events=None, paths=None, log_every=None):
        n = len(flights)
        if n == 0:
            raise ValueError("a lockstep batch needs at least one vehicle")
        nrot = {f.sim.vehicle.n_rotors for f in flights}
        if len(nrot) != 1:
            raise ValueError(f"a lockstep batch flies one rotor count; these vehicles have {sorted(nrot)}")
        for f in flights:
            if f.t != 0.0 or len(f.noise.rows) != f.noise.i:
                raise ValueError("a lockstep batch starts from unflown Flights (their noise streams from the first row)")
        self.flights = flights
        self.n = n
        self.columns = flights[0].columns
        self.dt = np.array([f.dt for f in flights])
        self.method = np.array([f.method for f in flights], dtype=np.int64)
        self.n_ticks = np.asarray(n_ticks, dtype=np.int64).reshape(n)
        groups = [f.groups() for f in flights]
        # stacked copies of every group's arrays, in the order `tick` takes them
        self.plant, self.sensor, self.world, self.fsw = (
            tuple(_stack([g[k][j] for g in groups]) for j in range(len(groups[0][k]))) for k in range(4))
        self.nwp = np.array([len(f.wps) for f in flights], dtype=np.int64)
        self.gens = List([f.noise.gen for f in flights])
        ev = [sorted((int(k), W.INPUT_SLOTS[name], float(v)) for k, name, v in (events[i] if events else []))
              for i in range(n)]
        self.events = np.zeros((n, max(1, max(len(e) for e in ev)), 3))
        for i, e in enumerate(ev):
            if e:
                self.events[i, :len(e)] = e
        self.n_events = np.array([len(e) for e in ev], dtype=np.int64)
        self.next_event = np.zeros(n, dtype=np.int64)
        pts = [np.zeros((0, 2)) if paths is None or paths[i] is None else np.asarray(paths[i], float).reshape(-1, 2)
               for i in range(n)]
        self.paths = np.zeros((n, max(1, max(len(p) for p in pts)), 2))
        for i, p in enumerate(pts):
            self.paths[i, :len(p)] = p
        self.n_path = np.array([len(p) for p in pts], dtype=np.int64)
        self.acc = np.zeros((n, _NMET))
        self.acc[:, _MIN_COS_TILT] = 1.0
        self.acc[:, _MAX_HEIGHT] = -np.inf
        self.acc[:, _E0] = self.plant[0][:, L.E]
        self.arrival = np.full((n, max(1, int(self.nwp.max()))), np.nan)
        self.log_every = np.zeros(n, dtype=np.int64) if log_every is None else np.asarray(log_every, np.int64)
        logged = np.flatnonzero(self.log_every > 0)
        self.log_slot = np.zeros(n, dtype=np.int64)
        self.log_slot[logged] = np.arange(len(logged))
        rows = max([-(-int(self.n_ticks[i]) // int(self.log_every[i])) for i in logged], default=0)
        self.logs = np.zeros((max(1, len(logged)), rows, len(self.columns)))
        self.log_n = np.zeros(n, dtype=np.int64)
        self._no_row = np.empty(0)
        self._noise = np.empty((NOISE_BLOCK, NNOISE))

    @property
    def done(self) -> bool:
        """Every vehicle has flown its ticks or stopped."""
        return bool(np.all((self.acc[:, _STOPPED] > 0) | (self.acc[:, _TICKS] >= self.n_ticks)))

    def run(self, n_ticks: int | None = None) -> None:
        """Fly every vehicle up to n_ticks more ticks (None: to its end)."""
        n_run = int(self.n_ticks.max()) if n_ticks is None else int(n_ticks)
        run_lockstep(self.plant, self.sensor, self.world, self.fsw, self.nwp, self.gens, self.dt, self.method,
                  self.n_ticks, self.events, self.n_events, self.next_event, self.paths, self.n_path,
                  self.acc, self.arrival, self.log_every, self.log_slot, self.logs, self.log_n, self._no_row,
                  self._noise, n_run)

    @property
    def steps(self) -> int:
        """Vehicle-ticks flown so far, all vehicles."""
        return int(self.acc[:, _TICKS].sum())

    def log(self, i: int) -> np.ndarray:
        """The kept log rows of vehicle i (rows, len(self.columns)); empty unless log_every[i] > 0."""
        if self.log_every[i] <= 0:
            return np.zeros((0, len(self.columns)))
        return self.logs[self.log_slot[i], :self.log_n[i]].copy()

    def metrics(self, i: int) -> dict:
        """Vehicle i's metrics so far (units in the names; see sim/flightspec.py `fly_specs` for each key)."""
        a, x, fm = self.acc[i], self.plant[0][i], self.fsw[3][i]
        ticks = int(a[_TICKS])
        ct = a[_CT_MAX], a[_CT_SQ], a[_CT_N]
        if a[_REACHED] == 0.0:
            ct = a[_CT_MAX_ALL], a[_CT_SQ_ALL], a[_CT_N_ALL]
        has_path = self.n_path[i] >= 2
        st = int(fm[W.FM_STATE])
        arr = [None if math.isnan(v) else float(v) for v in self.arrival[i, :self.nwp[i]]]
        return {
            "flown_s": ticks * float(self.dt[i]),
            "max_cross_track_error_m": (float(ct[0]) if ct[2] > 0 else None) if has_path else None,
            "rms_cross_track_error_m": (float(math.sqrt(ct[1] / ct[2])) if ct[2] > 0 else None) if has_path else None,
            "final_fsm_state": st, "final_state": W.STATE_NAMES[st],
            "land_reason": W.LAND_REASONS[int(fm[W.FM_LAND_REASON])],
            "waypoint_arrival_s": arr, "all_waypoints_reached": all(v is not None for v in arr),
            "max_tilt_deg": math.degrees(math.acos(min(max(a[_MIN_COS_TILT], -1.0), 1.0))), "max_height_m": float(a[_MAX_HEIGHT]),
            "final_position_m": [float(v) for v in x[L.X:L.Z + 1]],
            "final_speed_m_s": float(np.linalg.norm(x[L.VX:L.VZ + 1])),
            "final_battery_v": float(battery_voltage(x[L.E], self.plant[1][i])),
            "energy_used_j": float(x[L.E] - a[_E0]),
        }
