"""The 3D view's DOP layer: what it draws at a point is sim/dop's DOP (and camera count) there, in the
legend's colour; layers are computed in a worker and cached per height; each vehicle drawn with its plan."""
import socket

import numpy as np
import pytest

from backend.dop_layer import colors_for, legend, load_layer_config, rgb
from server_fixtures import make_state, wait_for
from sim.dop.cameras import CameraArray
from sim.dop.config import load_camera_file
from sim.dop.dop import evaluate


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def view(tmp_path_factory):
    from backend.view3d import View3D
    state = make_state(tmp_path_factory.mktemp("view"), start=False)
    v = View3D(state, port=_free_port())
    v.start()
    yield v
    v.stop()


def _shown(view, layer, height, ideal=False):
    view.request_layer(layer, height, ideal)
    return wait_for(lambda: (s := view.layer_shown) and s["layer"] == layer and s["height_m"] == pytest.approx(height)
                    and s["ideal"] == ideal and s, timeout=120)


@pytest.mark.parametrize("layer, field", [("PDOP", "pdop"), ("HDOP", "hdop"), ("VDOP", "vdop")])
def test_the_layer_at_a_point_is_sim_dop_there_in_the_legend_colour(view, layer, field):
    cams = CameraArray.from_config(load_camera_file())
    s = _shown(view, layer, 0.8)
    g = s["grids"]
    i, j = int(np.argmin(abs(g.x - 1.2))), int(np.argmin(abs(g.y + 0.7)))     # a point off the centre
    point = np.array([[g.x[i], g.y[j], 0.8]])
    expected = float(getattr(evaluate(point, cams), field)[0])
    assert g.values(layer)[j, i] == pytest.approx(expected, rel=1e-9)
    k = j * len(g.x) + i                               # the point cloud's row of that grid point
    assert s["points"][k] == pytest.approx(point[0])
    cfg = view.layers.cfg
    band = sum(expected > lv for lv in cfg.dop_levels)
    assert tuple(s["colors"][k]) == rgb(cfg.dop_colors[band])
    assert legend(layer, cfg)[band][0] == cfg.dop_colors[band]


def test_visible_camera_count_layer_and_fov(view):
    cams = CameraArray.from_config(load_camera_file())
    s = _shown(view, "visible cameras", 2.0)
    g = s["grids"]
    i, j = int(np.argmin(abs(g.x + 2.5))), int(np.argmin(abs(g.y - 1.5)))     # near a corner
    point = np.array([[g.x[i], g.y[j], 2.0]])
    assert g.count[j, i] == int(evaluate(point, cams).count[0])
    ideal = _shown(view, "visible cameras", 2.0, ideal=True)["grids"]
    assert ideal.count[j, i] == int(evaluate(point, cams, ideal=True).count[0]) >= g.count[j, i]
    assert (ideal.count >= g.count).all() and (ideal.count > g.count).any()     # the FOV hides cameras


def test_layers_are_cached_per_height_and_heights_snap_to_the_slider(view):
    first = view.layers.get(1.5)
    first.result(timeout=120)
    assert view.layers.get(1.5) is first
    view.request_layer("PDOP", 1.4999)
    s = wait_for(lambda: (x := view.layer_shown) and x["height_m"] == pytest.approx(1.5) and x, timeout=120)
    assert s["grids"] is first.result()
    view.request_layer("PDOP", 99.0)                     # beyond the slider: its top
    wait_for(lambda: (x := view.layer_shown) and x["height_m"] == pytest.approx(view.layers.cfg.height_range_m[1]))


def test_colour_scale_bands_and_untracked():
    cfg = load_layer_config()
    c = colors_for("PDOP", np.array([1.0, 1.7, 100.0, np.nan]), cfg)
    assert [tuple(x) for x in c] == [rgb(cfg.dop_colors[0]), rgb(cfg.dop_colors[1]), rgb(cfg.dop_colors[-1]),
                                     rgb(cfg.untracked_color)]
    counts = colors_for("visible cameras", np.array([0, 3, 40]), cfg)
    assert [tuple(x) for x in counts] == [rgb(cfg.count_colors[0]), rgb(cfg.count_colors[3]), rgb(cfg.count_colors[-1])]
    assert legend("VDOP", cfg)[-1][1].startswith("untracked")


def test_two_vehicles_each_drawn_with_its_own_plan(tmp_path):
    from backend.fleet import arm_planned
    from backend.settings import load_settings
    from backend.state import build_state
    from backend.commands.serve import seed_missions
    from backend.view3d import View3D
    from sim.planning.problem import IdvdMission
    from sim.config import read_yaml
    from sim.mission import MISSION_DIR

    settings = load_settings().model_copy(update={"data_dir": tmp_path, "operator_token": "x" * 12})
    state = build_state(settings, vehicles=2)            # loops not started: arming applies at once
    seed_missions(state)
    v = View3D(state, port=_free_port())
    try:
        assert set(v.vehicles) == {"qb1", "qb2"}
        arm_planned(IdvdMission.model_validate(read_yaml(MISSION_DIR / "idvd_exchange.yaml")), state)
        v._follow_missions()
        starts = {}
        for name in ("qb1", "qb2"):
            path, obstacle = v._plan_handles[name]
            starts[name] = state.sessions[name].feeder.plan.reference.position[0]
            assert len(v._marks[name]["handles"]) == 1         # the hover at its start
        assert starts["qb1"][0] == pytest.approx(-1.5) and starts["qb2"][0] == pytest.approx(1.5)
        before = v._plan_handles["qb1"]
        v._follow_missions()
        assert v._plan_handles["qb1"] is before               # nothing changed: nothing redrawn
    finally:
        v.server.stop()
        v.layers.close()
        state.stop()


def test_each_vehicle_is_drawn_with_the_rotors_of_its_own_file(tmp_path):
    """The view draws the rotors where each vehicle file puts them: the Qball's four on 0.2 m arms (discs 0.45 x
    the 0.283 m between neighbouring hubs = 0.127 m, rotor 2 at the front), a hexarotor's six on a 0.25 m circle
    (neighbours 0.25 m apart: 0.1125 m; R1 and R6 at the front)."""
    from backend.settings import VehicleSlot, load_settings
    from backend.state import build_state
    from backend.view3d import View3D
    from sim.config import CONFIG_DIR

    base = load_settings()
    slots = [base.vehicles[0], VehicleSlot(name="hex", start_position_m=(0.0, -1.0, 0.0),
                                           vehicle_file=CONFIG_DIR / "vehicle" / "hexarotor.yaml")]
    settings = base.model_copy(update={"data_dir": tmp_path, "operator_token": "x" * 12, "vehicles": slots})
    state = build_state(settings, vehicles=2)
    v = View3D(state, port=_free_port())
    try:
        qb, hexa = v.rotors[slots[0].name], v.rotors["hex"]
        assert len(qb) == 4 and len(hexa) == 6
        assert [tuple(np.round(h.position[:2], 6)) for h in qb] == [(-0.2, 0.0), (0.2, 0.0), (0.0, 0.2), (0.0, -0.2)]
        assert qb[0].radius == pytest.approx(0.45 * 0.2 * np.sqrt(2)) and hexa[0].radius == pytest.approx(0.1125, rel=1e-5)   # the file: 0.216506 for 0.25 cos 30
        red = (220, 60, 60)
        assert [tuple(h.color) == red for h in qb] == [False, True, False, False]
        assert [tuple(h.color) == red for h in hexa] == [True, False, False, False, False, True]
    finally:
        v.server.stop()
        v.layers.close()
        state.stop()
