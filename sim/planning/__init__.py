"""IDVD optimal trajectory planner (inverse dynamics in the virtual domain; thesis chapters VII-VIII).

Modules, one job each:

- `polynomials`: 7th-order path polynomials of the virtual arc (eq. 60-63)
- `speed`: speed factor lambda(tau) and the tau-to-time conversion (eq. 64-72)
- `flatness`: acceleration -> roll, pitch, thrust (eq. 48-50)
- `obstacles`: signed distances to cylinders, boxes, spheres
- `kernel`: compiled cost evaluation (the inner loop of the search)
- `problem`: mission files (pydantic) and the numeric problem
- `idvd`: Nelder-Mead with restarts -> Plan
- `trajectory`: closed-form trajectory, sampling at 200 Hz
- `report`: final check on the dense samples
- `replan`: re-planning from the current state, discrepancy test
- `mission`: plan_mission(), PlanResult, JSON and CSV
- `figures`: PNG figures (matplotlib Agg)
- `variants`: seeded family of variants of the thesis mission (benchmark, tests)

World frame W: x North, y West, z Up; gravity along -z.
"""
from .idvd import Plan, plan
from .mission import PlanResult, plan_mission, write_reference_csv
from .problem import IdvdMission, Problem, build_problem, load_mission
from .replan import needs_replan, replan, splice
from .trajectory import Reference, Trajectory

__all__ = ["IdvdMission", "Plan", "PlanResult", "Problem", "Reference", "Trajectory", "build_problem",
           "load_mission", "needs_replan", "plan", "plan_mission", "replan", "splice", "write_reference_csv"]
