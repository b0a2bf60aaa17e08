"""Runs inside RotorPy's own environment (created by bench_sim.py): a closed-loop hover, timed.

Prints one JSON line: steps, wall seconds, steps per second.  Not part of the project's code path.
"""
import json
import sys
import time

import numpy as np
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.vehicles.crazyflie_params import quad_params
from rotorpy.vehicles.multirotor import Multirotor

steps = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
dt = 0.005
vehicle = Multirotor(quad_params)
ctrl = SE3Control(quad_params)
state = {k: np.array(v, float) for k, v in vehicle.initial_state.items()}
flat = {"x": np.array([0.0, 0.0, 0.5]), "x_dot": np.zeros(3), "x_ddot": np.zeros(3), "x_dddot": np.zeros(3),
        "x_ddddot": np.zeros(3), "yaw": 0.0, "yaw_dot": 0.0, "yaw_ddot": 0.0}
rng = np.random.default_rng(0)
t0 = time.perf_counter()
for k in range(steps):
    meas = dict(state)
    meas["x"] = state["x"] + 0.0005 * rng.standard_normal(3)   # comparable sensor noise on position
    u = ctrl.update(k * dt, meas, flat)
    state = vehicle.step(state, u, dt)
wall = time.perf_counter() - t0
print(json.dumps({"steps": steps, "wall_s": wall, "steps_per_s": steps / wall, "final_z": float(state["x"][2])}))
