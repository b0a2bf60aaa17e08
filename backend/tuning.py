"""The tune service: recordings -> identified vehicle -> proposed gains and their report (CLI and console jobs).

`qball tune` and the console's "Tune from this flight" job (backend/workers.py, a worker process, never the
loop's) both call `tune_from_recordings`; the design itself is sim/control/tuning.py.  Nothing here applies
gains: the console applies what the operator picks, through the gain path of backend/api/params.py.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml


class TuneError(ValueError):
    """A tune that cannot run: the message names the input and the reason (one line)."""


def _interlock_check(vehicle, rules=None):
    from backend.interlocks import gain_errors
    from backend.settings import load_settings

    rules = rules or load_settings().interlocks

    def check(g):
        return [e["msg"] for e in gain_errors(g, vehicle, rules)]
    return check


def tune_from_recordings(paths: list[Path], vehicle_file: Path | None = None, gains_file: Path | None = None,
                         targets_file: Path | None = None, controller: str | None = None, progress=None,
                         names: list[str] | None = None, base_sim=None, gains=None, budget: dict | None = None,
                         rules=None) -> dict:
    """Identify, design, predict; return {"report": dict (JSON-able), "gains_yaml": text of the proposed gains}.

    The vehicle: `vehicle_file` (the CLI), or `base_sim` (the station's SimConfig); the gains in force: `gains`
    (a GainsConfig), else `gains_file`, else the vehicle file's.  budget: the recording reader's limits; rules:
    the station's interlocks (default configs/server.yaml's).
    """
    from sim.config import CONFIG_DIR, ConfigError, apply_overrides, load_sim_config
    from sim.control.gains import gains_for, load_gains
    from sim.control.tuning import identified_sim, load_targets, tune
    from sim.diagnosis.calibrate import calibrate
    from sim.diagnosis.signals import DiagnosisError
    from sim.recording import RecordingError

    from backend.recording_input import read_for_diagnosis

    say = progress or (lambda f, m: None)
    if controller == "lqr":
        raise TuneError("--controller lqr: the flight software has no full-state LQR position controller to tune "
                        "(the quanser structure's inner loop is the LQR, and `--controller quanser` tunes its weight r)")
    if base_sim is None:
        vehicle_file = Path(vehicle_file) if vehicle_file else CONFIG_DIR / "vehicle" / "qball_x4.yaml"
    try:
        targets = load_targets(targets_file)
        base = base_sim if base_sim is not None else load_sim_config(vehicle=vehicle_file)
        vehicle = base.vehicle
        current = gains if gains is not None else (load_gains(gains_file) if gains_file else gains_for(vehicle))
        if controller and controller != current.controller:
            current = apply_overrides(current, {"controller": controller}, "--controller")
        names = names or [Path(p).name for p in paths]
        recs = [read_for_diagnosis(Path(p), vehicle, n, **(budget or {}))[0] for p, n in zip(paths, names)]
        say(0.02, "identifying the vehicle (calibrate)")
        cal = calibrate(recs, base, names=names, single_flight=True,
                        progress=lambda f, m: say(0.02 + 0.3 * f, m))
        ident = identified_sim(cal.values, base)
    except (ConfigError, DiagnosisError, RecordingError) as e:
        raise TuneError(str(e).splitlines()[0]) from None
    check = _interlock_check(vehicle, rules)
    try:
        res = tune(current, base, ident, [r.without_truth() for r in recs], targets, check=check,
                   skipped=cal.skipped, progress=lambda f, m: say(0.35 + 0.65 * f, m))
    except (ConfigError, ValueError, ArithmeticError, np.linalg.LinAlgError) as e:
        raise TuneError(f"the design failed on the identified vehicle: {e}".splitlines()[0]) from None
    refused = check(res.proposed)
    say(0.98, "estimating the flown step responses")
    from sim.analysis.step_response import predicted_steps, step_responses
    from sim.control.tuning import plant_vehicle
    plant = plant_vehicle(ident)
    steps = {"flown": {n: step_responses(r) for n, r in zip(names, recs)},
             "predicted": {"current": predicted_steps(current, vehicle, plant),
                           "proposed": predicted_steps(res.proposed, vehicle, plant)}}
    report = {
        "flights": names, "vehicle": vehicle.name, "controller": current.controller,
        "identified": {"fitted": cal.values, "held": cal.held, "skipped": cal.skipped, "at_bound": cal.at_bound,
                       "validated_out_of_sample": len(recs) > 1,
                       "validation": cal.validation},
        "decisions": [{"loop": d.group, "tuned": d.tuned, "why": d.why} for d in res.decisions],
        "not_excited": res.not_excited,
        "loops": {"current": res.loops_current, "proposed": res.loops_proposed,
                  "proposed_on_file": res.loops_file_proposed},
        "prediction": res.prediction,
        "step_response": steps,
        "changes": {k: {"current": a, "proposed": b} for k, (a, b) in res.changes.items()},
        "interlocks": refused,
        "proposed": res.proposed.model_dump(),
    }
    header = (f"# Gains proposed by `qball tune` from {', '.join(names)} on {vehicle.name}: "
              + "; ".join(f"{d.group} {'tuned' if d.tuned else 'kept'}" for d in res.decisions) + "\n"
              + "".join(f"#   {k}: {a!r} -> {b!r}\n" for k, (a, b) in res.changes.items()))
    return {"report": report, "gains_yaml": header + yaml.safe_dump(res.proposed.model_dump(), sort_keys=False)}


def step_plot(report: dict, out: Path) -> Path:
    """The first flight's estimated step responses against the current and the proposed gains' predictions."""
    from sim.analysis.step_response import step_figure

    name, flown = next(iter(report["step_response"]["flown"].items()))
    pred = report["step_response"]["predicted"]
    return step_figure(flown, {"predicted, current gains": pred["current"], "predicted, proposed gains": pred["proposed"]},
                       out, title=f"{name}: flown (estimated from set point and measured motion) against the design")
