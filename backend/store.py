"""Files the server keeps under its data folder: missions, gain presets, recordings.

Names are checked (letters, digits, `-`, `_`, `.`) so a request can never reach
outside its folder, and only regular files (never a symlink) are listed or
read.  Missions are validated on upload against their schema, the vehicle's
command limits, the station's gains and simulator (a mission's overrides must
be valid too: nothing is stored that arming would refuse or silently ignore)
and the lab's flyable zone; a violation is a `MissionRejected` carrying
pydantic-style error entries (loc, msg), which the API returns as a 422.
Stored files are read through the bounded YAML loader and cached by
(mtime, size), so listing missions costs a stat per file.
"""
from __future__ import annotations

import errno
import os
import re
import stat
import threading
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from backend.settings import Zone
from sim.config import merge_patch
from sim.guidance.waypoints import FsmConfig
from sim.safeyaml import YamlError, loads

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")
MAX_STORED_BYTES = 1_000_000


class MissionRejected(ValueError):
    def __init__(self, errors: list[dict]):
        super().__init__("; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in errors))
        self.errors = errors


class StoreFull(OSError):
    """The data folder cannot take the file: 507 (no space) or 503 (not writable); the message names it."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status, self.message = status, message

    def __str__(self):
        return self.message


def check_name(name: str, what: str = "name") -> str:
    # no '/' and no leading '.', so a name is always one file directly in its folder
    if not isinstance(name, str) or not NAME_RE.match(name):
        shown = repr(name)[:60] if isinstance(name, str) else type(name).__name__
        raise ValueError(f"{what} {shown}: use letters, digits, '-', '_' and '.' (not starting with one of "
                         "the last three), at most 100 characters")
    return name


def _err(loc, msg):
    return {"loc": list(loc), "msg": msg, "type": "value_error"}


def _pydantic_errors(e: ValidationError, prefix=()) -> list[dict]:
    return [{"loc": [*prefix, *x["loc"]], "msg": x["msg"].removeprefix("Value error, "), "type": x["type"]}
            for x in e.errors()]


def validate_mission(data: Any, zone: Zone, fsm: FsmConfig, gains=None, sim=None, rules=None):
    """A mission of any registered kind (sim/missions/) from a parsed JSON/YAML document, with the lab's rules.

    The kind's model, its zone check and its own refusals (`station_errors`); given the station's simulator
    `sim`, its vehicle's limits (`vehicle_errors`).  gains, sim: the station's; a mission's gains_overrides and
    sim_overrides are applied to them and must validate (with the command-unit rules of backend/gainrules.py
    and, given the interlock settings `rules`, the loops' stability margins) to be accepted.
    """
    from sim.missions import UnknownKind, kind_of

    if not isinstance(data, dict):
        raise MissionRejected([_err(["body"], "a mission is a mapping (JSON object / YAML mapping)")])
    try:
        kind = kind_of(data)
        model = kind.model
    except UnknownKind as e:
        raise MissionRejected([_err(["kind"], str(e))]) from None
    except ImportError:
        raise MissionRejected([_err(["kind"], f"{data.get('kind')} missions need the planner, not installed")]) from None
    try:
        m = model.model_validate(data)
    except ValidationError as e:
        raise MissionRejected(_pydantic_errors(e)) from None
    try:
        check_name(m.name, "name")
    except ValueError as e:
        raise MissionRejected([_err(["name"], str(e))]) from None
    from backend.interlocks import mission_zone_errors
    errors = mission_zone_errors(m, zone, fsm)
    errors += kind.station_errors(m)
    if sim is not None:
        errors += kind.vehicle_errors(m, sim.vehicle)
    errors += override_errors(m, gains, sim, rules)
    if errors:
        raise MissionRejected(errors)
    return m


def override_errors(m, gains, sim, rules=None) -> list[dict]:
    """The mission's gains_overrides / sim_overrides (its kind's `overrides`) applied to the station's configs:
    their errors."""
    from sim.missions import kind_of

    sim_overrides, gains_overrides = kind_of(m).overrides(m)
    errors = []
    if gains is not None and gains_overrides:
        from backend.gainrules import command_unit_errors
        from backend.interlocks import gain_errors
        try:
            g = type(gains).model_validate(merge_patch(gains.model_dump(), gains_overrides))
        except ValidationError as e:
            errors += _pydantic_errors(e, ("gains_overrides",))
        else:
            if sim is not None:
                found = gain_errors(g, sim.vehicle, rules, gains) if rules is not None else command_unit_errors(g, sim.vehicle)
                errors += [{**x, "loc": ["gains_overrides", *x["loc"]]} for x in found]
    if sim is not None and sim_overrides:
        try:
            type(sim).model_validate(merge_patch(sim.model_dump(), sim_overrides))
        except ValidationError as e:
            errors += _pydantic_errors(e, ("sim_overrides",))
    return errors


def _storage(folder: Path, e: OSError) -> StoreFull:
    if e.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)):
        return StoreFull(507, f"folder {folder}: no space left ({e.strerror})")
    return StoreFull(503, f"folder {folder} cannot be written: {e.strerror or e}")


class Folder:
    """A folder of named files with one suffix."""

    def __init__(self, path: Path, suffix: str):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.suffix = suffix
        self._cache: dict[str, tuple[tuple, Any]] = {}
        self._lock = threading.Lock()

    def file(self, name: str) -> Path:
        check_name(name)
        return self.path / (name if name.endswith(self.suffix) else name + self.suffix)

    def names(self) -> list[str]:
        out = []
        for p in self.path.glob(f"*{self.suffix}"):
            try:
                if stat.S_ISREG(p.lstat().st_mode) and NAME_RE.match(p.name):
                    out.append(p.name[: -len(self.suffix)])
            except OSError:
                continue
        return sorted(out)

    def exists(self, name: str) -> bool:
        try:
            return stat.S_ISREG(self.file(name).lstat().st_mode)
        except (OSError, ValueError):
            return False

    def save(self, name: str, data: dict) -> Path:
        f = self.file(name)
        tmp = f.with_suffix(f.suffix + ".tmp")
        try:
            tmp.write_text(yaml.safe_dump(data, sort_keys=False))
            tmp.replace(f)   # atomic: a reader never sees half a file
        except OSError as e:
            tmp.unlink(missing_ok=True)
            raise _storage(self.path, e) from None
        return f

    def load(self, name: str) -> dict:
        """The stored document; FileNotFoundError if absent (or not a regular file), ValueError if unreadable."""
        f = self.file(name)
        try:
            st = f.lstat()
        except OSError:
            raise FileNotFoundError(name) from None
        if not stat.S_ISREG(st.st_mode):
            raise FileNotFoundError(name)
        key = (st.st_mtime_ns, st.st_size, st.st_ino)
        with self._lock:
            hit = self._cache.get(name)
            if hit and hit[0] == key:
                return hit[1]
        if st.st_size > MAX_STORED_BYTES:
            raise ValueError(f"{f.name}: larger than {MAX_STORED_BYTES} bytes")
        try:
            fd = os.open(f, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
            with os.fdopen(fd, "rb") as fh:
                raw = fh.read(MAX_STORED_BYTES + 1)
        except OSError:
            raise FileNotFoundError(name) from None
        try:
            data = loads(raw, f.name, max_bytes=MAX_STORED_BYTES)
        except YamlError as e:
            raise ValueError(str(e)) from None
        if not isinstance(data, dict):
            raise ValueError(f"{f.name}: not a mapping")
        with self._lock:
            self._cache[name] = (key, data)
        return data
