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
