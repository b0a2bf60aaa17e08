"""Compare a flight recorded over the link with an in-process simulated flight of the same mission.

Two views (positions in W, m; times in s):

- `by_segment`: what the link could spoil.  From the moment the vehicle starts
  flying a new command (its own `cmd_*` echoed in the telemetry, `rx_cmd_*`
  in the station's recording, on the vehicle's clock `rx_t`), its reported
  position is compared with the in-process flight's from the same command
  change.  Latency shifts and stalls of either process do not move it.
- `by_station_time`: the recording as the operator sees it, sample by sample
  on the station's clock `t`; includes the latency (about one round trip) and
  any shift of the state machine's transitions.
"""
from __future__ import annotations

import numpy as np

from sim.recording import Recording

AXES = ("mocap_x", "mocap_y", "mocap_z")


def command_changes(t: np.ndarray, cmd: np.ndarray, step_m: float = 0.01, group_s: float = 0.5) -> list[float]:
    """Times at which a command (n, 3) starts to move by more than step_m per row (changes grouped)."""
    jump = np.flatnonzero(np.linalg.norm(np.diff(cmd, axis=0), axis=1) > step_m) + 1
    out: list[float] = []
    for j in jump:
        if not out or t[j] - out[-1] > group_s:
            out.append(float(t[j]))
    return out


def vehicle_view(rec: Recording) -> tuple[np.ndarray, dict]:
    """The telemetry of a station recording, each message once, on the vehicle's clock."""
    t = rec["rx_t"]
    keep = np.isfinite(t)
    keep[1:] &= np.diff(t) > 0
    names = AXES + ("rx_cmd_x", "rx_cmd_y", "rx_cmd_z")
    return t[keep], {n: rec[n][keep] for n in names}


def transitions(t: np.ndarray, state: np.ndarray) -> tuple[list[float], list[int]]:
    i = np.flatnonzero(np.diff(state) != 0) + 1
    return [float(t[j]) for j in i], [int(state[j]) for j in i]


def _stats(d: np.ndarray) -> dict:
    d = d[np.isfinite(d)]
    return {"n": int(d.size), "rms_m": float(np.sqrt(np.mean(d ** 2))) if d.size else float("nan"),
            "max_m": float(np.abs(d).max()) if d.size else float("nan")}


def by_segment(station: Recording, ref: Recording) -> dict:
    tv, veh = vehicle_view(station)
    link_starts = command_changes(tv, np.column_stack([veh["rx_cmd_x"], veh["rx_cmd_y"], veh["rx_cmd_z"]]))
    ref_starts = command_changes(ref["t"], np.column_stack([ref["cmd_x"], ref["cmd_y"], ref["cmd_z"]]))
    out = {"segments_link": len(link_starts), "segments_ref": len(ref_starts)}
    if len(link_starts) != len(ref_starts):
        return out
    ends = link_starts[1:] + [float(tv[-1])]
    for axis in AXES:
        diffs = []
        for s0, s1, r0 in zip(link_starts, ends, ref_starts):
            seg = (tv >= s0) & (tv < s1)
            tau = tv[seg] - s0
            ok = tau <= ref["t"][-1] - r0
            diffs.append(veh[axis][seg][ok] - np.interp(r0 + tau[ok], ref["t"], ref[axis]))
        out[axis] = _stats(np.concatenate(diffs))
    return out


def by_station_time(station: Recording, ref: Recording) -> dict:
    out = {axis: _stats(station[axis] - np.interp(station["t"], ref["t"], ref[axis])) for axis in AXES}
    t_link, s_link = transitions(station["t"], station["fsm_state"])
    t_ref, s_ref = transitions(ref["t"], ref["fsm_state"])
    out["states_link"], out["states_ref"] = s_link, s_ref
    if s_link == s_ref:
        out["transition_shift_s"] = [round(a - b, 4) for a, b in zip(t_link, t_ref)]
    if "rx_t" in station:
        lag = station["rx_t"] - station["t"]
        out["vehicle_minus_station_clock_s"] = float(np.nanmedian(lag))
    return out
