"""The interpolator and update switch of the IDVD architecture (thesis Fig. 62) for a live vehicle loop.

`ReferenceFeeder` is what the server's 200 Hz loop runs for an IDVD mission:
while the vehicle takes off and hovers at the start it does nothing; once the
state machine is in continuous hover it switches the guidance source to the
trajectory and, every tick, hands the reference at the manoeuvre time to the
vehicle.  Every `check_period_s` it compares the measured state with the
reference and, past the threshold, re-plans from the measured state on the
executor it was given (a re-plan takes a few ms, longer than a tick: the
station's is a worker process, backend/workers.py `replanner`; by default a
thread); the new plan is taken at the next tick after it is ready, and only if
it is feasible.
"""
from __future__ import annotations

import concurrent.futures as cf
import math
import threading

import numpy as np

from sim.control.gains import ReplanSettings
from sim.guidance import waypoints as W

from .fly import REPLAN_END_GUARD_S, reference_rows
from .idvd import Plan
from .replan import needs_replan, replan

_POOL = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="replan")


class StartTogether:
    """The vehicles of one coordinated mission begin their plans at once: each feeder reports when its
    vehicle hovers at its start and waits there until all of them do (the plans share one time axis)."""

    def __init__(self, n: int):
        self.n = n
        self._arrived: set[int] = set()
        self._lock = threading.Lock()

    def arrive(self, key: int) -> bool:
        """Record that vehicle `key` is at its start; True once all n are."""
        with self._lock:
            self._arrived.add(key)
            return len(self._arrived) >= self.n


class ReferenceFeeder:
    def __init__(self, plan: Plan, settings: ReplanSettings, together: StartTogether | None = None,
                 executor: cf.Executor | None = None):
        self.plan = plan
        self.executor = executor or _POOL
        self.settings = settings
        self.together = together
        self.t_start: float | None = None      # vehicle time when the manoeuvre began, s
        self.replans: list[dict] = []
        self._pending: cf.Future | None = None
        self._last_check = -math.inf
        self._last_replan = -math.inf

    @property
    def tau(self) -> float | None:
        return None if self.t_start is None else self._tau

    def step(self, vehicle, measured: np.ndarray | None = None) -> None:
        """Before a tick: start the manoeuvre, feed the reference, run the update switch.

        measured: (2, 3) measured position and velocity in W, or None (no re-planning).
        """
        if self.t_start is None:
            if vehicle.state == W.ST_CONT_HOVER and (self.together is None or self.together.arrive(id(self))):
                self.t_start = vehicle.t
                vehicle.set_input("guidance", 1)
            else:
                return
        if vehicle.state not in (W.ST_GOTO, W.ST_HOVER, W.ST_CONT_HOVER):
            return                              # landing, landed, aborted: the operator has it
        self._tau = vehicle.t - self.t_start
        if self._pending is not None and self._pending.done():
            self._take_replan()
        r = reference_rows(self.plan, np.array([self._tau]))[0]
        vehicle.set_reference(r[0:3], r[3:6], r[6:9], float(r[9]))
        if measured is not None:
            self._update_switch(measured)

    def _update_switch(self, measured: np.ndarray) -> None:
        s = self.settings
        tau = self._tau
        if (not s.enabled or self._pending is not None or len(self.replans) >= s.max_replans
                or tau - self._last_check < s.check_period_s):
            return
        self._last_check = tau
        t_plan = tau - self.plan.t_offset_s
        if tau - self._last_replan < s.min_interval_s or t_plan >= self.plan.reference.t[-1] - REPLAN_END_GUARD_S:
            return
        ref_state = self.plan.state_at(t_plan)
        meas = np.stack([measured[0], measured[1], ref_state[2], ref_state[3]])
        if needs_replan(ref_state, meas, s.threshold_m):
            self._last_replan = tau
            self._pending = self.executor.submit(replan, self.plan, t_plan, meas)
            self.replans.append({"t_s": tau, "discrepancy_m": float(np.linalg.norm(meas[0] - ref_state[0]))})

    def _take_replan(self) -> None:
        fut, self._pending = self._pending, None
        try:
            new = fut.result()
        except Exception as e:  # noqa: BLE001 - an unusable re-plan leaves the old reference in force
            self.replans[-1].update(feasible=False, error=str(e))
            return
        self.replans[-1].update(feasible=bool(new.feasible))
        if new.feasible:
            self.plan = new
