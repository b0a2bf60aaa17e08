"""A recording offered for diagnosis (CLI or REST): read within budgets, one flight, inputs plausible.

The diagnosis fits a model to the recorded PWM, so a PWM of 1e300 does not fail:
it "finds" a mass error.  Before any fitting, every PWM value must be finite and
within the vehicle's command range (with a margin for a vehicle whose range is
wider than its file says), and a file of several flights is cut to one.
"""
from __future__ import annotations

import numpy as np

from sim.recording import Recording, RecordingError
from sim.readers import read_recording

PWM_MARGIN = 0.5        # of the command span, each side


def check_inputs(rec: Recording, vehicle, source: str) -> None:
    lo, hi = float(vehicle.pwm_min), float(vehicle.pwm_max)
    m = PWM_MARGIN * (hi - lo)
    for i in range(1, vehicle.n_rotors + 1):
        name = f"pwm{i}"
        if name not in rec:
            continue
        v = rec[name]
        # blank (NaN) is a missing row, which the diagnosis skips; infinite or out of range is not a command
        bad = np.isinf(v) | (v < lo - m) | (v > hi + m)
        if bad.any():
            k = int(np.argmax(bad))
            raise RecordingError(f"{source}: column '{name}', data row {k + 1}: {v[k]:g} is outside "
                                 f"{vehicle.name}'s command range {lo:g}..{hi:g} ({vehicle.command_unit})")


def read_for_diagnosis(path, vehicle, source: str, **budget) -> tuple[Recording, str]:
    """(the recording to diagnose, a note: '' or which flight of several). Errors name `source`, not path."""
    try:
        # any format (sim/readers/), within the budgets of this entry point
        rec = read_recording(path, vehicle, **budget)
    except RecordingError as e:
        raise RecordingError(str(e).replace(str(path), source)) from None
    note = ""
    flights = rec.flights()
    if len(flights) > 1:
        k = int(np.argmax([len(f) for f in flights]))
        rec = flights[k]
        note = f"{len(flights)} flights in the file (time restarts); diagnosing the longest, flight {k + 1}"
    check_inputs(rec, vehicle, source)
    return rec, note


def vehicle_of_format(path):
    """(vehicle file, sentence) of a log format only one vehicle writes (a Crazyflie's); None otherwise, or when
    the file cannot be read (the read that follows says why)."""
    from sim.readers import ReaderError, format_vehicle
    try:
        return format_vehicle(path)
    except ReaderError:
        return None
