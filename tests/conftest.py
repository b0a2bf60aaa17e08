"""Fixtures shared by the tests, and the hooks that let pytest-xdist run them on every core.

The plain `pytest` runs the tests on one pytest-xdist worker per core (`-n auto --dist loadgroup`, pyproject.toml's
`addopts`; `-n 0` runs them in this process).  Three things make that safe and fast:

- a cold numba cache is filled once, in the controller, before the workers start (`pytest_sessionstart`):
  otherwise every worker compiles the same flight loop at the same time (numba's cache writes are atomic,
  a temporary file then `os.replace`, so two compiles of one function are safe, only wasted);
- a test that uses a module- or class-scoped fixture of its own module runs on the same worker as every
  other user of it (an `xdist_group` per module, `--dist loadgroup`): the fixture (a server, a browser,
  a simulated flight) is built once, not once per worker;
- the modules that hold slow tests are handed out first (the longest work first, so that the last
  minute is not one worker finishing a slow module while the other idles).

Every test binds its ports to port 0 (or asks the kernel for a free one) and writes under `tmp_path`.
"""
from pathlib import Path

import numpy as np
import pytest

from sim import layout as L
from sim.config import load_sim_config
from sim.vehicle import initial_state, vehicle_params


@pytest.fixture(scope="session")
def cfg():
    return load_sim_config()


@pytest.fixture
def p(cfg):
    return vehicle_params(cfg)


def hover_u(p):
    """Hover duty from model.md: u_i = 0.05 + m g / (4 K) = 0.0786125 (K: the Qball's linear thrust coefficient)."""
    return p[L.PWM_MIN] + p[L.MASS] * p[L.G] / (4 * p[L.THRUST_C + 1])


@pytest.fixture
def airborne(p):
    """At rest 1 m above the floor with the motors spun up to hover."""
    return initial_state(p, position=(0.0, 0.0, 1.0), motors=hover_u(p) - p[L.PWM_MIN])


def link_layout_file(path, **timing):
    """The thesis link layout with some of its timing changed (seconds), written to path (a YAML file)."""
    import yaml
    from backend.link.layout import load_link_config
    d = load_link_config().model_dump()
    d["timing"].update(timing)
    path.write_text(yaml.safe_dump(d))
    return path


def command(codec, **fields):
    """A link message vector (codec: a MessageCodec) with the named fields set, every other field zero."""
    v = np.zeros(codec.n)
    for k, x in fields.items():
        v[codec.index[k]] = x
    return v


# ------------------------------------------------------------------ pytest-xdist
def _xdist_workers(config) -> int:
    """How many xdist workers this run uses (0: no xdist, or this process is a worker)."""
    if hasattr(config, "workerinput"):
        return 0
    n = getattr(config.option, "numprocesses", None) or 0
    return n if isinstance(n, int) else 0


def _cold_compiled_modules() -> list[Path]:
    """The modules of `sim` that numba caches (`cache=True`) with no index file newer than their source in
    `sim.NUMBA_CACHE` (backend/firstrun.py's test, over every cached module, not only the flight loop's)."""
    import sim
    if sim.NUMBA_CACHE is None:
        return []
    cold = []
    for src in sorted(sim.PACKAGE.rglob("*.py")):
        if "__pycache__" in src.parts or "cache=True" not in src.read_text(encoding="utf-8"):
            continue
        stamp = src.stat().st_mtime
        if not any(f.stat().st_mtime >= stamp for f in sim.NUMBA_CACHE.rglob(f"{src.stem}.*.nbi")):
            cold.append(src)
    return cold


def warm_numba_cache() -> None:
    """Compile (or load) every cached kernel the tests call with more than one worker: the flight loop
    (tick, run, run_reference), the lockstep batch and the planner's kernels."""
    from sim.flight import Flight
    from sim.lockstep import Lockstep
    from sim.planning import kernel
    f = Flight(seed=0)
    f.tick()
    f.run(0.01)
    f.run_reference(np.zeros((2, 10)))
    Lockstep([Flight(seed=1), Flight(seed=2)], [4, 4]).run()
    kernel.warm_up()


def pytest_sessionstart(session):
    """In the xdist controller, before the workers start: compile into numba's cache what is cold there
    (a fresh clone, or sim/ changed: the cache is per digest of the sources), so that the workers load it
    instead of each compiling the same functions side by side."""
    if _xdist_workers(session.config) < 2:
        return
    cold = _cold_compiled_modules()
    if not cold:
        return
    print(f"\nconftest: compiling {len(cold)} cold numba modules once for the workers...", flush=True)
    warm_numba_cache()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(session, config, items):
    """On an xdist worker (before xdist reads the marks): group the users of a module's own module- or
    class-scoped fixtures, and put the modules with slow tests first (order within a module kept)."""
    if not hasattr(config, "workerinput"):
        return
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None or item.get_closest_marker("xdist_group"):
            continue
        module = item.nodeid.split("::", 1)[0]
        for name in info.names_closure:
            defs = info.name2fixturedefs.get(name) or ()
            if any(d.scope in ("module", "class") and d.baseid == module for d in defs):
                item.add_marker(pytest.mark.xdist_group(module))
                break
    slow_modules = {i.nodeid.split("::", 1)[0] for i in items if i.get_closest_marker("slow")}
    items.sort(key=lambda i: i.nodeid.split("::", 1)[0] not in slow_modules)
