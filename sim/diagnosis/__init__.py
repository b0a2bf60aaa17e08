"""Sim-vs-real mismatch diagnosis (docs/spec/diagnosis.md).

    diagnose(recording, vehicle_cfg=None, progress=None) -> dict    the JSON of diagnosis.md
    render_report(result, recording) -> str                        one self-contained HTML page

Modules: signals (filtering, differentiation, alignment), motors (PWM -> motor
states), model (nominal + effect models, residuals), effects (the vocabulary),
fitting (least squares, uncertainty), selection (blocked CV, forward selection),
locate/regimes (mismatch windows), heightmap (the thesis' K_map), replay
(re-simulation through sim.dynamics), summary (sentences), pipeline (the entry
point), report (HTML), generate (the proof set), experiments (its results table).
"""


def __getattr__(name: str):
    # the pipeline (scipy, the replay's simulator) and the report (matplotlib) load when first used: the fit
    # pool (parallel.py) imports in milliseconds, and its forkserver starts while the command imports these
    if name == "diagnose":
        from sim.diagnosis.pipeline import diagnose
        return diagnose
    if name == "render_report":
        from sim.diagnosis.report import render_report
        return render_report
    if name == "DiagnosisError":
        from sim.diagnosis.signals import DiagnosisError
        return DiagnosisError
    raise AttributeError(f"module 'sim.diagnosis' has no attribute {name!r}")
