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
from sim.diagnosis.pipeline import diagnose
from sim.diagnosis.report import render_report
from sim.diagnosis.signals import DiagnosisError

__all__ = ["diagnose", "render_report", "DiagnosisError"]
