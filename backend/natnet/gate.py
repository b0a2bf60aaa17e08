"""The plausibility gate: which Optitrack frames of the vehicle's rigid body the station flies on.

A frame from Motive's own address (the client's source filter,
backend/natnet/client.py) can still be wrong: a mislabelled trackable, a
reflection, a lab PC that streams replayed data, or a forger on Motive's
machine.  Every frame is judged against the trusted track before it is used:

- `outside`: the position is outside the given bounds (the lab's plus a
  margin, within what the link layout can carry to the vehicle);
- `jump`: further from the last trusted position than `max_step_m` plus
  `max_speed_m_s` x the time since it (and likewise the heading);
- `velocity`: the track's velocity with this frame would exceed
  `max_speed_m_s`;
- `prediction`: further than `prediction_tolerance_m` (+ 1/2
  `accel_uncertainty_m_s2` tau^2, tau the time since the last trusted frame)
  from where the vehicle is predicted to be: the last trusted position and
  velocity, driven by the horizontal acceleration its attitude commands
  (model.md: x'' = g theta, y'' = -g phi in the heading frame, from the
  telemetry's estimated roll and pitch).

A refused frame is counted by reason and never flown on.  The pose is trusted
only after `acquire_frames` consecutive consistent frames.  The Optitrack and
the prediction disagree, and the gate latches `diverged`, when within
`divergence_window_s`: frames keep arriving with none plausible; or more than
`divergence_refused_fraction` of them are refused (two streams for one body:
a forger among Motive's frames walks the track, whichever stream it follows);
or the trusted track's horizontal velocity changed by more than
`imu_velocity_tolerance_m_s` beyond what the attitude accelerations integrate
to (a track pulled away smoothly while the vehicle hovers).  Latched (a
failsafe: the station treats the motion capture as lost, so its state machine
and the vehicle land) until `reset()` (a new flight armed).  Frames that stop
altogether are the reader's business (the pose's age, the state machine's
motion-capture timeout).

Pure and synchronous: times in, verdicts out (the station's loop calls it with
the frames that arrived since its last tick).
"""
from __future__ import annotations

import math
from collections import Counter, deque

from backend.natnet.config import PlausibilitySettings

G_M_S2 = 9.81
REASONS = ("outside", "jump", "velocity", "prediction")
MIN_DT_S = 1e-3          # two frames closer than this in time are judged as this far apart


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def attitude_acceleration(roll: float, pitch: float, yaw: float) -> tuple[float, float]:
    """W horizontal acceleration (m/s^2) a level-thrust quadrotor at this attitude has (model.md, small angles):
    g theta along the heading, -g phi across it, rotated by the heading into W.  (0, 0) if any is not finite."""
    if not (math.isfinite(roll) and math.isfinite(pitch) and math.isfinite(yaw)):
        return 0.0, 0.0
    ax_h, ay_h = G_M_S2 * pitch, -G_M_S2 * roll
    c, s = math.cos(yaw), math.sin(yaw)
    return c * ax_h - s * ay_h, s * ax_h + c * ay_h


class PoseGate:
    """See the module docstring.  `bounds`: ((x, y, z) low, (x, y, z) high) in W, m, margins included
    (backend/link/vehicle.py: the lab's bounds plus `bounds_margin_m`, within the layout's range), or None."""

    def __init__(self, cfg: PlausibilitySettings, bounds=None):
        self.cfg = cfg
        self.bounds = None if bounds is None else (tuple(float(v) for v in bounds[0]),
                                                   tuple(float(v) for v in bounds[1]))
        self.rejected: Counter = Counter()
        self.accepted = 0
        self.last_reject = ""
        self.diverged = ""            # why the gate stopped trusting (latched until reset), "" while not
        self.divergences = 0
        self._last_reject_t = -math.inf
        self._now = -math.inf
        self.reset()

    def reset(self) -> None:
        """Forget the track (and a latched divergence): the pose is acquired afresh."""
        self.trusted = False
        self.diverged = ""
        self._run = 0                 # consecutive consistent frames while acquiring
        self._p = None                # last trusted position (x, y, z), its yaw and time
        self._yaw = 0.0
        self._t = 0.0
        self._v = [0.0, 0.0, 0.0]
        self._first_reject_t = None   # time of the first refusal since the last trusted frame
        self._judged: deque = deque()  # (t, refused) of the frames within the window
        self._n_refused = 0            # how many of them were refused
        self._vel: deque = deque()     # (t, vx, vy, integrated attitude acceleration x, y) of trusted frames
        self._iax = self._iay = 0.0
    # ------------------------------------------------------------------ judging
    def offer(self, pos, yaw: float, t: float, accel_w=(0.0, 0.0)) -> str:
        """Judge one tracked frame at time t (s): '' when it is trusted (the track moves on), else the reason."""
        x, y, z = (float(v) for v in pos)
        reason = self._outside(x, y, z)
        if not reason and self._p is not None:
            reason = self._judge(x, y, z, float(yaw), t, accel_w)
        if self.trusted:
            self._window(t, bool(reason))
        if reason:
            self.rejected[reason] += 1
            self.last_reject = f"{reason}: ({x:.3g}, {y:.3g}, {z:.3g}) m"
            self._last_reject_t = t
            if self._first_reject_t is None:
                self._first_reject_t = t
            if not self.trusted:
                self._run = 0
            return reason
        self._first_reject_t = None
        if not self.trusted:
            self._run += 1
            if self._run >= self.cfg.acquire_frames and not self.diverged:
                self.trusted = True
        self._p, self._yaw, self._t = (x, y, z), float(yaw), t
        if self.trusted:
            self.accepted += 1
            self._consistent(t)
        return "" if self.trusted and not self.diverged else "acquiring"

    def _window(self, t: float, refused: bool) -> None:
        """Many frames refused within the window: two streams for one body (a forger among Motive's frames,
        or a swapped trackable), whichever the track follows: diverged."""
        w, c = self._judged, self.cfg
        w.append((t, refused))
        self._n_refused += refused
        while w and w[0][0] < t - c.divergence_window_s:
            self._n_refused -= w.popleft()[1]
        n_bad = self._n_refused
        if not self.diverged and len(w) >= c.acquire_frames and n_bad > c.divergence_refused_fraction * len(w):
            self._diverge(f"{n_bad} of the last {len(w)} Optitrack frames in {c.divergence_window_s:g} s were "
                          f"implausible (last: {self.last_reject}): the pose diverged from the prediction")

    def _consistent(self, t: float) -> None:
        """The track's horizontal velocity change over the window against what the attitude commanded."""
        c, h = self.cfg, self._vel
        h.append((t, self._v[0], self._v[1], self._iax, self._iay))
        while len(h) > 1 and h[1][0] <= t - c.divergence_window_s:
            h.popleft()
        t0, vx0, vy0, ix0, iy0 = h[0]
        if t - t0 < 0.5 * c.divergence_window_s or self.diverged:
            return
        dvx, dvy = (self._v[0] - vx0) - (self._iax - ix0), (self._v[1] - vy0) - (self._iay - iy0)
        miss = math.hypot(dvx, dvy)
        if miss > c.imu_velocity_tolerance_m_s:
            self._diverge(f"the Optitrack track's velocity changed {miss:.2f} m/s more in {t - t0:.2f} s than "
                          f"the vehicle's attitude can explain: the pose diverged from the prediction (the IMU "
                          f"disagrees)")

    def _diverge(self, why: str) -> None:
        self.diverged = why
        self.divergences += 1
        self.trusted = False

    def _outside(self, x, y, z) -> str:
        b = self.bounds
        if b is None:
            return ""
        lo, hi = b
        inside = all(lo[i] <= v <= hi[i] for i, v in enumerate((x, y, z)))
        return "" if inside else "outside"

    def _judge(self, x, y, z, yaw, t, accel_w) -> str:
        c = self.cfg
        tau = max(t - self._t, MIN_DT_S)
        px, py, pz = self._p
        step = math.sqrt((x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2)
        if step > c.max_step_m + c.max_speed_m_s * tau:
            return "jump"
        if abs(_wrap(yaw - self._yaw)) > c.max_yaw_step_rad + c.max_yaw_rate_rad_s * tau:
            return "jump"
        ax, ay = accel_w
        vx, vy, vz = self._v
        k = min(1.0, tau / c.velocity_time_constant_s)
        meas = ((x - px) / tau, (y - py) / tau, (z - pz) / tau)
        pred_v = (vx + ax * tau, vy + ay * tau, vz)
        v_new = [(1.0 - k) * pv + k * mv for pv, mv in zip(pred_v, meas)]
        if self.trusted and math.sqrt(sum(v * v for v in v_new)) > c.max_speed_m_s:
            return "velocity"
        if self.trusted:
            ex = x - (px + vx * tau + 0.5 * ax * tau * tau)
            ey = y - (py + vy * tau + 0.5 * ay * tau * tau)
            ez = z - (pz + vz * tau)
            if math.sqrt(ex * ex + ey * ey + ez * ez) > c.prediction_tolerance_m + \
                    0.5 * c.accel_uncertainty_m_s2 * tau * tau:
                return "prediction"
        self._v = v_new
        self._iax += ax * tau
        self._iay += ay * tau
        return ""

    def check(self, t: float) -> str:
        """Called once a tick: latch `diverged` when frames have been refused, none trusted, for the window."""
        self._now = t
        f = self._first_reject_t
        if self.trusted and not self.diverged and f is not None and t - f >= self.cfg.divergence_window_s:
            self._diverge(f"no plausible Optitrack frame for {t - f:.2f} s while frames arrive "
                          f"(last refused: {self.last_reject}): the pose diverged from the prediction")
        return self.diverged

    def health(self) -> dict:
        return {"trusted": self.trusted, "accepted": self.accepted, "rejected": dict(self.rejected),
                "rejected_total": int(sum(self.rejected.values())), "last_reject": self.last_reject,
                "diverged": self.diverged, "divergences": self.divergences,
                "rejected_recently": self._now - self._last_reject_t <= self.cfg.report_hold_s}
