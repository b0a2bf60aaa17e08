"""Typed settings of the diagnosis (`configs/diagnosis/diagnosis.yaml`): filters, guards, selection rules.

Every threshold the diagnosis uses is a named field here, validated at load time.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field

from sim.config import CONFIG_DIR, _Strict, load

DIAGNOSIS_DIR = CONFIG_DIR / "diagnosis"


class Filters(_Strict):
    imu_window_s: float = Field(gt=0)
    consistency_window_s: float = Field(gt=0)
    battery_window_s: float = Field(gt=0)
    sonar_window_s: float = Field(gt=0)
    physics_rate_hz: float = Field(gt=0)
    consistency_rate_hz: float = Field(gt=0)


class Guards(_Strict):
    min_duration_s: float = Field(gt=0)
    min_airborne_s: float = Field(gt=0)
    gap_factor: float = Field(gt=1)
    settle_s: float = Field(ge=0)
    floor_margin_m: float = Field(ge=0)
    floor_guard_s: float = Field(ge=0)
    max_mocap_gap_s: float = Field(ge=0)
    sonar_margin_m: float = Field(ge=0)


class Selection(_Strict):
    blocks: int = Field(ge=4)
    max_block_s: float = Field(3.0, ge=0, description="a longer flight gets more blocks, none longer than this (s); "
                                                       "0: always `blocks`")
    folds: int = Field(ge=2)
    guard_s: float = Field(ge=0)
    prescreen: int = Field(ge=1)
    max_findings: int = Field(ge=1)
    min_relative_gain: float = Field(gt=0, lt=1)
    min_block_z: float = Field(gt=0)
    min_parameter_z: float = Field(gt=0)
    parameter_penalty: float = Field(ge=0)
    tie_z: float = Field(ge=0)
    tie_fraction: float = Field(ge=0, lt=1)
    max_other_worsening: float = Field(ge=0, description="a fit may worsen another signal's held-out SSE by this "
                                                         "fraction at most; more is a sign of physics outside "
                                                         "the vocabulary")


class Locate(_Strict):
    window_s: float = Field(gt=0)
    threshold: float = Field(gt=0)
    min_length_s: float = Field(ge=0)
    merge_s: float = Field(ge=0)
    max_per_signal: int = Field(ge=1)


class Replay(_Strict):
    horizon_s: float = Field(gt=0)
    every_s: float = Field(gt=0)
    trim_window_s: float = Field(0.0, ge=0, description=(
        "the vehicle's trim at each replay start, a state like its rates: the model's mean roll/pitch angular-"
        "acceleration residual over this window before the start, flown as a CG offset and reported beside the "
        "plain replay as `with_trim` (replay.py); 0: not computed"))
    loop_time_constant_s: float = Field(0.0, ge=0, description=(
        "the closed loop's disturbance-rejection time constant, s: with the trim (trim_window_s > 0), the trim "
        "also drifts over the horizon, against the rotors' roll/pitch moment low-passed with this time constant "
        "(the commands' moment below the attitude loop's bandwidth mirrors a disturbance the model lacks), "
        "reported as `with_trim_drift` (replay.py); 0: not computed"))
    loop_gain_window_s: float = Field(0.0, ge=0, description=(
        "the share of the low-passed moment the loop cancels is regressed over this window before each start, s; "
        "0: over the whole airborne flight before the start (its segment)"))
    loop_gain_min_evidence_s: float = Field(2.5, ge=0, description=(
        "no share (the plain trim) with fewer airborne rows than this before a start, s"))


class Calibration(_Strict):
    trim_block_s: float = Field(2.0, ge=0, description=(
        "`qball calibrate` fits the rotation's dynamics (inertia, motor lag, drag) with the mean angular-"
        "acceleration residual of each block of this length removed, blind to a slowly varying moment the model "
        "lacks; 0: one fit on the full band"))

class Transients(_Strict):
    smooth_s: float = Field(gt=0, description="window of the per-rotor thrust-loss estimate, s")
    threshold_z: float = Field(gt=0, description="a window: the loss estimate above this many of its noise stds")
    min_length_s: float = Field(ge=0)
    merge_s: float = Field(ge=0, description="windows closer than this are one")
    min_windows: int = Field(ge=2, description="recurring: at least this many windows")
    max_size_spread: float = Field(gt=0, description="the windows' sizes agree: std / mean at most this")
    min_loss: float = Field(gt=0, lt=1, description="a smaller mean loss is not a transient fault")
    exclude_s: float = Field(ge=0, description="rows this close to a window are left out of the term regression")


class Discovery(_Strict):
    enabled: bool = True
    max_terms: int = Field(ge=1, description="terms per signal the sparse regression may choose")
    min_relative_gain: float = Field(gt=0, lt=1)
    min_block_z: float = Field(gt=0)
    min_parameter_z: float = Field(gt=0)
    parameter_penalty: float = Field(ge=0)
    min_term_share: float = Field(ge=0, lt=1, description="each term's held-out gain: at least this share of the "
                                                          "signal's error")
    precedence_z: float = Field(ge=0, description="a discovered term beats a plausible vocabulary finding with "
                                                  "fewer parameters only when better by this many standard errors")
    plot_points: int = Field(ge=10, description="points of each entry's before/after series in the JSON")
    transients: Transients


class Parallel(_Strict):
    cli_worker_processes: int = Field(0, ge=0, description=(
        "processes of `qball diagnose` / `qball calibrate` for the independent fits (candidates of a forward "
        "step, cross-validation folds, left-out flights), the default of their --jobs; 0: one per core, 1: "
        "all in the command's own process (no pool)"))
    station_worker_processes: int = Field(1, ge=1, description=(
        "processes a diagnosis run by the station's analysis worker (backend/workers.py, already one process "
        "per analysis, niced) may start for its fits; 1: none, the fits run in that worker"))


class DiagnosisSettings(_Strict):
    filters: Filters
    guards: Guards
    selection: Selection
    locate: Locate
    replay: Replay
    calibration: Calibration = Calibration()
    parallel: Parallel = Parallel()

    discovery: Discovery


@lru_cache(maxsize=4)
def _load(path: str) -> DiagnosisSettings:
    return load(DiagnosisSettings, path)


def without_discovery(st: DiagnosisSettings) -> DiagnosisSettings:
    """The same settings with the discovery stage switched off (`qball diagnose --no-discovery`)."""
    return st.model_copy(update={"discovery": st.discovery.model_copy(update={"enabled": False})})


def load_settings(path: str | Path | None = None) -> DiagnosisSettings:
    """The diagnosis settings (default `configs/diagnosis/diagnosis.yaml`)."""
    return _load(str(Path(path) if path else DIAGNOSIS_DIR / "diagnosis.yaml"))
