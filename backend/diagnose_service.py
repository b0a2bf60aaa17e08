"""Diagnose one recording file as `qball diagnose` does: the service below the command and the archive batch.

`diagnose_file` is what `qball diagnose RECORDING` runs and what each task of `qball diagnose --batch`
(backend/campaign/archive.py) runs, so both read any format and give the same answer and errors.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from backend.errors import UserError, first_of
from backend.recording_input import read_for_diagnosis, vehicle_of_format
from sim.config import ConfigError
from sim.diagnosis import DiagnosisError, diagnose, render_report
from sim.diagnosis.pipeline import load_vehicle_config
from sim.diagnosis.settings import load_settings, without_discovery
from sim.diagnosis.trim import compare, hover_trim
from sim.recording import RecordingError


def diagnose_file(path: Path, vehicle: str | None = None, baseline: list[str] = (), report: bool = False,
                  progress=None, on_note=None, discovery: bool = True, pool=None) -> tuple[dict, str | None, dict]:
    """Diagnose one recording file as `qball diagnose` does: (result JSON, HTML report or None, its meta).

    Any problem with the file, the vehicle or the fit is a UserError of one line naming the file
    (also what `qball diagnose --batch` records in its table for a bad file).
    pool: a sim.diagnosis.parallel.FitPool for the fits (`qball diagnose --jobs`); None: in this process.
    """
    path = Path(path)
    try:
        from_format = vehicle_of_format(path) if vehicle is None else None
        if from_format:
            vehicle = from_format[0]
        cfg = load_vehicle_config(vehicle)
        rec, note = read_for_diagnosis(path, cfg.vehicle, str(path))
        if from_format and on_note:       # said once the file has read (a bad file's error stays one line)
            on_note(f"{path}: {from_format[1]}")
        if note and on_note:
            on_note(f"{path}: {note}")
        trim = hover_trim_against(rec, path, cfg, list(baseline)) if baseline else None
        try:
            st = load_settings() if discovery else without_discovery(load_settings())
            result = diagnose(rec.without_truth(), cfg, progress=progress, name=path.name, settings=st, pool=pool)
        except DiagnosisError as e:
            if trim is None:
                has_pwm = "pwm1" in rec and np.isfinite(np.asarray(rec["pwm1"], float)).any()
                if has_pwm:      # what this log can still show: the commands of steady hover
                    raise DiagnosisError(f"{str(e).splitlines()[0]}; its motor commands can still be compared with "
                                         f"the same vehicle's good flights: add --baseline GOOD...") from None
                raise
            # no motion data to fit the model to (e.g. no IMU, no pitch): the trim is what can be said
            result = {"recording": path.name, "findings": [], "verdict": "trim only",
                      "selection": {"untestable": {"model fit": str(e).splitlines()[0]}}}
        if trim is not None:
            result["hover_trim"] = trim
        if from_format:
            result["vehicle_file"] = str(from_format[0])
        html = render_report(result, rec.without_truth(), cfg) if report and "data" in result else None
        return result, html, dict(rec.meta)
    except ConfigError as e:      # names its own file
        raise UserError(first_of(e)) from None
    except (RecordingError, DiagnosisError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise UserError(msg if str(path) in msg else f"{path}: {msg}") from None
    except (OSError, MemoryError) as e:
        raise UserError(f"{path}: {e}") from None
    except UserError:
        raise
    except Exception as e:  # noqa: BLE001 - a file must never end in a traceback (diagnosis.md)
        raise UserError(f"{path}: cannot diagnose this recording ({type(e).__name__}: {e})".splitlines()[0]) from None


def hover_trim_against(rec, path: Path, cfg, baseline: list[str]) -> dict:
    """The flight's hover trim compared with the same vehicle's good flights (sim/diagnosis/trim.py), JSON-able."""
    try:
        good = [hover_trim(read_for_diagnosis(Path(b), cfg.vehicle, b)[0], cfg.vehicle, Path(b).name) for b in baseline]
        flight = hover_trim(rec, cfg.vehicle, path.name)
        out = compare(flight, good, cfg.vehicle)
    except ValueError as e:       # RecordingError is one: each says which file and why
        raise RecordingError(str(e)) from None
    return {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in out.items()}
