"""The live 3D view (viser, its own port): every vehicle with its trail, waypoints and plan, obstacles, the
lab, the cameras, and a DOP layer (PDOP/HDOP/VDOP bands and isolines, or the visible-camera count, at a
chosen height, with its legend; backend/dop_layer.py computes it in a worker process).

It reads the sessions' snapshots on its own thread, at its mode's rate (`low`:
`view.low_rate_hz`, `full`: `view.update_hz`; chosen in the console, POST /api/view), never per
loop tick and never touching the control loops; the trails come from the station's telemetry
ring (backend/station_log.py) and are sent again at most `view.trail_hz`.  With no browser
showing the view (a console with the view off), nothing is sent at all.  viser's client renders
on demand, so the rate it is sent at is what a (software-rendered) browser pays.  A vehicle's
waypoints and plan are redrawn when its session arms another mission or takes a re-plan.  Its
panel shows the gains and guidance source in force but offers no control: viser's port has no
token and no lease, so a change arriving from a client is undone and the operator is pointed to
the console, where the token and lease are checked.  Its port checks Host and Origin as the
console's does (backend/guard.py): a DNS-rebound name is refused (400) and a WebSocket from a
page of another origin (403), so no web page in the operator's browser can read the live vehicle
state through it.  The DOP
layer's controls only change the picture; a height from a client is snapped to the
slider's steps, so at most a few dozen layers are ever computed (and cached).
viser's own panel starts minimised so it does not cover the view.
World frame W (x North, y West, z Up) is viser's frame as it is.

What it draws is what a real vehicle has: the vehicle at its motion-capture
pose (held where it was last tracked), its trail from the motion capture, the
height and the onboard attitude estimates in the plots.  The simulator's truth
is an extra overlay (a thin frame and a grey trail) only when the vehicle is
simulated (`session.source == "sim"`).
"""
from __future__ import annotations

import contextlib

import math
import threading
import time

import numpy as np

from sim.guidance.waypoints import Waypoint
from sim.rotation import quat_from_euler, quat_from_rotmat

ROTOR_DISC_FILL = 0.45    # a rotor's disc: this fraction of the distance to the nearest other hub
ROTOR_DISC_LIFT_M = 0.02  # drawn this far above its hub, clear of the cage's equator
PLOT_POINTS = 500       # the last 10 s of the 50 Hz history
VIEW_MODES = ("low", "full")     # the console's third mode, "off", does not load the view at all
IDLE_POLL_S = 0.25      # with no browser connected: how often the view looks again
VEHICLE_COLORS = ((90, 90, 200), (200, 90, 160), (60, 160, 90), (200, 140, 40))   # cage colours, in vehicle order
TRAIL_COLORS = ((20, 160, 160), (200, 60, 200), (40, 140, 40), (200, 120, 0))
READ_ONLY = "read-only here: change gains and guidance in the console (token and control lease)"
MEASURED_POSE = ("mocap_x", "mocap_y", "mocap_z", "mocap_roll", "mocap_pitch", "mocap_yaw")
TRUE_POSE = ("true_x", "true_y", "true_z", "true_roll", "true_pitch", "true_yaw")


def rotor_discs(hubs: np.ndarray) -> tuple[float, np.ndarray]:
    """The drawn rotors of a vehicle whose hubs (N, 3) are in B (x forward): the discs' radius (m, apart from
    each other) and which rotors are at the front (the farthest forward, drawn red)."""
    gaps = np.linalg.norm(hubs[:, None, :2] - hubs[None, :, :2], axis=-1)
    radius = ROTOR_DISC_FILL * float(gaps[~np.eye(len(hubs), dtype=bool)].min())
    front = hubs[:, 0] >= hubs[:, 0].max() - 0.1 * radius
    return radius, front


def pose_of(snap: dict, names=MEASURED_POSE):
    """(position (m), wxyz) of a telemetry snapshot's pose fields, W frame; None when one is missing (not tracked)."""
    v = [snap.get(n) for n in names]
    if any(x is None for x in v):
        return None
    return tuple(v[:3]), _quat_wxyz(*v[3:])


def track_of(history: np.ndarray, col: dict, names=MEASURED_POSE) -> np.ndarray:
    """(n, 3) positions of the history rows where the pose is known (W, m)."""
    if not len(history) or names[0] not in col:
        return np.zeros((0, 3))
    pts = history[:, [col[n] for n in names[:3]]]
    return pts[np.isfinite(pts).all(axis=1)]


class ViewPortTaken(OSError):
    """The 3D view's port is in use: the console would embed whatever answers there."""


def _quat_wxyz(roll, pitch, yaw):
    return tuple(float(v) for v in quat_from_euler(roll, pitch, yaw))


@contextlib.contextmanager
def _guarded_serve(view, settings):
    """While viser starts its server: every request it gets is first judged for Host and Origin as the
    console's are (backend/guard.py refusal), before viser's own handler (static files, the WebSocket)."""
    import websockets.asyncio.server as ws

    from backend.guard import refusal, station_names

    names = station_names(settings)
    origins = {o.lower().rstrip("/") for o in settings.allowed_origins}
    serve = ws.serve

    def guarded(*args, process_request=None, **kw):
        def check(connection, request):
            local = connection.local_address
            no = refusal(names, origins, request.headers.get("Host", ""), request.headers.get("Origin"),
                         str(local[0] if local else "").lower(),
                         (request.headers.get("Upgrade") or "").lower() == "websocket")
            if no is not None:
                view.refused += 1
                return connection.respond(no[0], no[1] + "\n")
            return process_request(connection, request) if process_request else None
        return serve(*args, process_request=check, **kw)
    ws.serve = guarded
    try:
        yield
    finally:
        ws.serve = serve


class View3D:
    def __init__(self, state, host: str = "127.0.0.1", port: int = 8080):
        import viser

        from backend.dop_layer import DopLayers

        self.state = state
        self.refused = 0                      # requests refused for their Host or Origin
        with _guarded_serve(self, state.settings):
            self.server = viser.ViserServer(host=host, port=port, label="Qball-X4", verbose=False)
        self.port = self.server.get_port()
        if port and self.port != port:
            # viser moves to the next free port; the console would then embed a stranger's page on `port`
            self.server.stop()
            raise ViewPortTaken(f"3D view port {port} is taken (by another program); free it, pass "
                                f"--viser-port, or --no-view")
        v = state.settings.view.lab_bounds_m
        self.layers = DopLayers((v.x, v.y))
        self._layer_request: tuple[str, float, bool] | None = None
        self._layer_pending = None            # (layer, future) being computed in the worker
        self._layer_handles: list = []
        self.layer_shown: dict | None = None  # what the DOP layer draws now (layer, height, grids, colours)
        self.truth: dict = {}        # per vehicle: the simulator's true pose, drawn once the vehicle is simulated
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="view3d", daemon=True)
        self._gain_sliders: dict = {}
        self._suppress = False
        self._drawn: dict[str, tuple] = {}    # per vehicle: the (mission, recording, plan) drawn
        self._marks: dict[str, dict] = {}     # per vehicle: waypoint handles and the active one
        self._plan_handles: dict[str, list] = {}
        self.mode = "low"
        self.updates = 0                      # scene updates sent (each one every vehicle's pose)
        # looking at the flyable zone from the South-East corner, above head height
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self.server.initial_camera.position = (-4.5, -4.0, 3.5)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.8)
        self._build_static()
        self._build_gui()

    # ------------------------------------------------------------ scene
    def _build_static(self):
        sc = self.server.scene
        v = self.state.settings.view.lab_bounds_m
        sc.add_grid("/lab/floor", width=v.x[1] - v.x[0], height=v.y[1] - v.y[0], cell_size=0.5,
                    position=((v.x[0] + v.x[1]) / 2, (v.y[0] + v.y[1]) / 2, 0.0))
        sc.add_box("/lab/bounds", color=(120, 120, 120), wireframe=True,
                   dimensions=(v.x[1] - v.x[0], v.y[1] - v.y[0], v.z[1] - v.z[0]),
                   position=((v.x[0] + v.x[1]) / 2, (v.y[0] + v.y[1]) / 2, (v.z[0] + v.z[1]) / 2))
        z = self.state.settings.flyable_zone
        sc.add_box("/lab/flyable_zone", color=(40, 170, 80), wireframe=True,
                   dimensions=(z.x_m[1] - z.x_m[0], z.y_m[1] - z.y_m[0], z.height_m[1] - z.height_m[0]),
                   position=((z.x_m[0] + z.x_m[1]) / 2, (z.y_m[0] + z.y_m[1]) / 2, (z.height_m[0] + z.height_m[1]) / 2))
        # each vehicle: a frame carrying its cage and its rotors, as its vehicle file places them (the front
        # ones red), named rotor1..N in the file's order
        self.vehicles, self.rotors = {}, {}
        for k, name in enumerate(self.state.sessions):
            node = f"/vehicles/{name}"
            vehicle = self.state.sims[name].vehicle
            self.vehicles[name] = sc.add_frame(node, axes_length=0.25, axes_radius=0.01)
            sc.add_icosphere(f"{node}/cage", radius=vehicle.radius_m, color=VEHICLE_COLORS[k % len(VEHICLE_COLORS)],
                             wireframe=True, subdivisions=2)
            hubs = np.array([r.position_m for r in vehicle.rotors], float)
            radius, front = rotor_discs(hubs)
            self.rotors[name] = [
                sc.add_cylinder(f"{node}/rotor{i}", radius=radius, height=0.01,
                                color=(220, 60, 60) if is_front else (60, 60, 60),
                                position=(float(x), float(y), float(z) + ROTOR_DISC_LIFT_M))
                for i, ((x, y, z), is_front) in enumerate(zip(hubs, front), start=1)]
            if len(self.state.sessions) > 1:
                sc.add_label(f"{node}/label", name, position=(0.0, 0.0, vehicle.radius_m + 0.1))
        self._cameras()

    def _cameras(self):
        """The Optitrack cameras as frusta with their FOV (configs/cameras/aseil.yaml)."""
        from sim.dop.cameras import CameraArray
        from sim.dop.config import load_camera_file

        cams = CameraArray.from_config(load_camera_file())
        for i in range(len(cams)):
            # R_world_from_camera with the optical axis along the camera's +z, as viser's frustum expects
            self.server.scene.add_camera_frustum(
                f"/cameras/{cams.names[i]}", fov=2 * math.atan(cams.tan_half_v[i]),
                aspect=float(cams.tan_half_h[i] / cams.tan_half_v[i]), scale=0.25, color=(200, 140, 20),
                wxyz=tuple(float(v) for v in quat_from_rotmat(np.asarray(cams.rotations[i], float))), position=tuple(cams.positions[i]))
            self.server.scene.add_label(f"/cameras/{cams.names[i]}/label", f"cam {cams.names[i]}")

    def _vehicle(self, vehicle: str | None) -> str:
        return vehicle or self.state.session.name

    def show_mission(self, waypoints: list[Waypoint], vehicle: str | None = None):
        """A vehicle's waypoints (default the first vehicle's) and the path between them."""
        name = self._vehicle(vehicle)
        sc = self.server.scene
        old = self._marks.pop(name, {})
        for h in old.get("handles", []) + old.get("path", []):
            h.remove()
        marks = {"waypoints": list(waypoints), "active": -1, "path": []}
        marks["handles"] = [self._waypoint(name, i, w, active=False) for i, w in enumerate(waypoints)]
        if len(waypoints) >= 2:
            pts = np.array([[w.x_m, w.y_m, w.height_m] for w in waypoints])
            marks["path"] = [sc.add_line_segments(f"/missions/{name}/path", points=np.stack([pts[:-1], pts[1:]], axis=1),
                                                  colors=(30, 120, 220), thickness=0.01)]
        self._marks[name] = marks

    def _waypoint(self, vehicle: str, i: int, w: Waypoint, active: bool):
        return self.server.scene.add_icosphere(
            f"/missions/{vehicle}/wp{i}", radius=0.07 if active else 0.05,
            color=(250, 170, 0) if active else (30, 120, 220), position=(w.x_m, w.y_m, w.height_m))

    def _highlight(self, vehicle: str, wp: int):
        """The vehicle's active waypoint in amber, the others in blue."""
        m = self._marks.get(vehicle)
        if not m or wp == m["active"]:
            return
        for i in (m["active"], wp):
            if 0 <= i < len(m["waypoints"]):
                m["handles"][i].remove()
                m["handles"][i] = self._waypoint(vehicle, i, m["waypoints"][i], active=(i == wp))
        m["active"] = wp

    def show_plan(self, positions: np.ndarray | None, obstacles: list[dict], vehicle: str | None = None):
        """A vehicle's planned path (None: no plan) and its mission's obstacles, in place of the previous ones."""
        name = self._vehicle(vehicle)
        sc = self.server.scene
        for h in self._plan_handles.pop(name, []):
            h.remove()
        handles = []
        if positions is not None:
            pts = np.asarray(positions)[:: max(1, len(positions) // 400)]
            if len(pts) >= 2:
                handles.append(sc.add_line_segments(f"/plans/{name}/path", points=np.stack([pts[:-1], pts[1:]], axis=1),
                                                    colors=(230, 120, 20), thickness=0.015))
        for i, ob in enumerate(obstacles):
            kind, c = ob.get("type"), ob.get("center_m")
            node = f"/obstacles/{name}/obstacle{i}"
            if kind == "cylinder":
                lo, hi = ob.get("z_range_m") or (0.0, self.state.settings.view.lab_bounds_m.z[1])
                handles.append(sc.add_cylinder(node, radius=float(ob["radius_m"]), height=hi - lo, color=(200, 50, 50),
                                               opacity=0.5, position=(c[0], c[1], (lo + hi) / 2)))
            elif kind == "sphere":
                handles.append(sc.add_icosphere(node, radius=float(ob["radius_m"]), color=(200, 50, 50),
                                                opacity=0.5, position=tuple(c)))
            elif kind == "box":
                handles.append(sc.add_box(node, dimensions=tuple(ob["size_m"]), color=(200, 50, 50), opacity=0.5,
                                          wxyz=_quat_wxyz(0.0, 0.0, math.radians(ob.get("yaw_deg", 0.0))),
                                          position=tuple(c)))
        self._plan_handles[name] = handles

    def _follow_missions(self):
        """Redraw a vehicle's waypoints and plan when its session armed another mission or took a re-plan."""
        for name, s in self.state.sessions.items():
            feeder = s.feeder
            plan = feeder.plan if feeder is not None else None
            key = (s.mission_name, id(s.waypoints), id(plan))
            if self._drawn.get(name) == key:
                continue
            self._drawn[name] = key
            self.show_mission(s.waypoints, name)
            obstacles = []
            if s.mission_name:
                try:
                    obstacles = self.state.missions.load(s.mission_name).get("obstacles") or []
                except (OSError, ValueError):
                    obstacles = []
            self.show_plan(None if plan is None else np.asarray(plan.reference.position), obstacles, name)

    # ------------------------------------------------------------ DOP layer
    def request_layer(self, layer: str, height_m: float, ideal: bool = False) -> None:
        """Show `layer` (backend.dop_layer.LAYERS, or "off") at this height: computed in the worker if new."""
        from backend.dop_layer import LAYERS

        c = self.layers.cfg
        lo, hi = c.height_range_m
        if layer not in ("off",) + LAYERS or not math.isfinite(height_m):
            return          # not one of the dropdown's (a client can send anything)
        h = round(min(hi, max(lo, height_m)) / c.height_step_m) * c.height_step_m
        self._layer_request = (layer, round(h, 6), bool(ideal))

    def _layer_step(self) -> None:
        """On the view's thread: start the requested layer's computation, draw it once it is ready."""
        if self._layer_request is not None:
            layer, h, ideal = self._layer_request
            self._layer_request = None
            if layer == "off":
                self._layer_pending = None
                self._clear_layer()
                self.layer_shown = None
                self.layer_note.content = "DOP layer off"
            else:
                self._layer_pending = (layer, self.layers.get(h, ideal))
                if not self._layer_pending[1].done():
                    self.layer_note.content = f"computing {layer} at {h:.2f} m ..."
        if self._layer_pending is not None and self._layer_pending[1].done():
            layer, fut = self._layer_pending
            self._layer_pending = None
            try:
                self._draw_layer(layer, fut.result())
            except Exception as e:  # noqa: BLE001 - the view stays up; the panel says why
                self.layer_note.content = f"DOP layer failed: {e}"

    def _clear_layer(self):
        for h in self._layer_handles:
            h.remove()
        self._layer_handles = []

    def _draw_layer(self, layer: str, g) -> None:
        from backend.dop_layer import DOP_FIELDS, colors_for, rgb
        from sim.dop.maps import grid_points

        c = self.layers.cfg
        sc = self.server.scene
        self._clear_layer()
        pts = grid_points(g.x, g.y, g.height_m)
        values = g.values(layer)
        colors = colors_for(layer, values, c)
        self._layer_handles.append(sc.add_point_cloud("/dop/points", points=pts.astype(np.float32), colors=colors,
                                                      point_size=c.point_size_m, point_shape="circle"))
        if layer in DOP_FIELDS:
            for k, segs in enumerate(g.isolines[DOP_FIELDS[layer]]):
                if len(segs):
                    p3 = np.concatenate([segs, np.full((len(segs), 2, 1), g.height_m)], axis=2)
                    self._layer_handles.append(sc.add_line_segments(
                        f"/dop/iso{k}", points=p3, colors=rgb(c.dop_colors[k + 1]), thickness=c.isoline_thickness))
        self._show_legend(layer)
        tracked = np.isfinite(g.pdop)
        v = values[tracked] if layer in DOP_FIELDS else values
        what = (f"median {np.median(v):.2f} over the whole lab's tracked points ({100 * tracked.mean():.0f} % of it; "
                "`qball dop map` gives the flyable zone's)"
                if layer in DOP_FIELDS and v.size else
                f"{int(values.min())} to {int(values.max())} cameras; 3 or more over {100 * (values >= 3).mean():.0f} %")
        self.layer_note.content = (f"**{layer}** at {g.height_m:.2f} m{' (FOV ignored)' if g.ideal else ''}: {what}  \n"
                                   f"grid {len(g.x)} x {len(g.y)} over the lab")
        self.layer_shown = {"layer": layer, "height_m": g.height_m, "ideal": g.ideal, "grids": g,
                            "points": pts, "colors": colors}

    def _show_legend(self, layer: str) -> None:
        from backend.dop_layer import legend_html

        if layer != self._legend_layer:
            self.layer_legend.content = legend_html(layer, self.layers.cfg)
            self._legend_layer = layer

    # ------------------------------------------------------------ GUI
    def _build_gui(self):
        from backend.dop_layer import LAYERS, legend_html

        gui = self.server.gui
        gui.main_panel.minimize()          # the view first: the operator opens the panel when wanted
        c = self.layers.cfg
        with gui.add_folder("Status"):
            self.status = gui.add_markdown("")
        with gui.add_folder("DOP layer"):
            self.layer_choice = gui.add_dropdown("layer", ("off",) + LAYERS, initial_value=c.default_layer)
            self.layer_height = gui.add_slider("height (m)", min=c.height_range_m[0], max=c.height_range_m[1],
                                               step=c.height_step_m, initial_value=c.default_height_m)
            self.layer_ideal = gui.add_checkbox("ignore FOV (ideal)", False)
            self.layer_note = gui.add_markdown("")
            self.layer_legend = gui.add_html(legend_html(c.default_layer, c))
            self._legend_layer = c.default_layer
            for h in (self.layer_choice, self.layer_height, self.layer_ideal):
                h.on_update(self._on_layer)
        with gui.add_folder("Gains (in force)", expand_by_default=False):
            specs = [("position.kp", 0.0, 10.0, 0.01), ("position.kd", 0.0, 10.0, 0.01),
                     ("position.ki", 0.0, 10.0, 0.01), ("limits.vlimit", 0.0, 5.0, 0.05),
                     ("limits.tlimit", 0.0, 0.8, 0.005), ("height.kp", 0.0, 1.0, 0.0005),
                     ("height.kd", 0.0, 1.0, 0.0005), ("heading.kp", 0.0, 1.0, 0.001), ("heading.kd", 0.0, 1.0, 0.001)]
            g = self.state.session.gains.model_dump()
            for path, lo, hi, step in specs:
                sec, key = path.split(".")
                v = float(g[sec][key])
                s = gui.add_slider(path, min=lo, max=max(hi, v), step=step, initial_value=v, disabled=True)
                s.on_update(self._on_gain(sec, key, s))
                self._gain_sliders[path] = s
            self.gain_status = gui.add_markdown(READ_ONLY)
        with gui.add_folder("Guidance", expand_by_default=False):
            dd = gui.add_dropdown("source", ["state machine", "trajectory"], initial_value="state machine",
                                  disabled=True)
            self._guidance = dd
            dd.on_update(self._on_guidance)
        from viser import uplot
        with gui.add_folder("Live plots", expand_by_default=False):
            names = list(self.state.sessions)
            self.plot_vehicle = gui.add_dropdown("vehicle", names, initial_value=names[0], visible=len(names) > 1)
            empty = (np.zeros(2), np.zeros(2), np.zeros(2))
            self.plot_h = gui.add_uplot(empty, (uplot.Series(label="t (s)"), uplot.Series(label="height (mocap)", stroke="green"),
                                                uplot.Series(label="command", stroke="black", dash=(4, 3))),
                                        title="height (m)", aspect=2.0, scales={"x": uplot.Scale(time=False)})
            self.plot_att = gui.add_uplot(empty, (uplot.Series(label="t (s)"), uplot.Series(label="roll (est.)", stroke="blue"),
                                                  uplot.Series(label="pitch (est.)", stroke="red")),
                                          title="roll, pitch (deg)", aspect=2.0, scales={"x": uplot.Scale(time=False)})

    def _on_gain(self, sec, key, slider):
        def handler(event):
            if self._suppress or event.client is None:
                return          # the server's own refresh
            self._suppress = True
            try:
                slider.value = float(getattr(getattr(self.state.session.gains, sec), key))
            finally:
                self._suppress = False
            self.gain_status.content = READ_ONLY
        return handler

    def _on_guidance(self, event):
        if self._suppress or event.client is None:
            return
        snap = self.state.session.snapshot() or {}
        self._suppress = True
        try:
            self._guidance.value = "trajectory" if (snap.get("guidance") or 0) > 0.5 else "state machine"
        finally:
            self._suppress = False
        self.gain_status.content = READ_ONLY

    def _on_layer(self, _event):
        try:
            h = float(self.layer_height.value)
        except (TypeError, ValueError):
            return
        self.request_layer(str(self.layer_choice.value), h, bool(self.layer_ideal.value))

    def refresh_gains(self, gains):
        g = gains.model_dump()
        self._suppress = True
        try:
            for path, s in self._gain_sliders.items():
                sec, key = path.split(".")
                v = float(g[sec][key])
                if v > s.max:
                    s.max = v
                s.value = v
        finally:
            self._suppress = False

    # ------------------------------------------------------------ live update
    @property
    def rate_hz(self) -> float:
        v = self.state.settings.view
        return v.update_hz if self.mode == "full" else v.low_rate_hz

    def set_mode(self, mode: str) -> None:
        if mode not in VIEW_MODES:
            raise ValueError(f"mode: '{mode}' is not one of {', '.join(VIEW_MODES)}")
        self.mode = mode

    def clients(self) -> int:
        return len(self.server.get_clients())

    def start(self):
        c = self.layers.cfg
        self.request_layer(c.default_layer, c.default_height_m)
        self._thread.start()

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self.layers.close()
        self.server.stop()

    def _run(self):
        v = self.state.settings.view
        k = 0
        next_t = time.monotonic()
        while not self._stop.is_set():
            self._layer_step()
            if not self.clients():
                self._stop.wait(IDLE_POLL_S)       # nobody looks: nothing to send
                next_t = time.monotonic()
                continue
            rate = self.rate_hz
            every = max(1, round(rate / v.trail_hz))      # trails and plots: at most trail_hz
            self._follow_missions()
            lines = []
            for n, (name, session) in enumerate(self.state.sessions.items()):
                snap = session.snapshot()
                if snap:
                    lines.append(self._draw(name, n, session, snap, v.trail_s, k % every == 0))
            if self.state.separation is not None:
                for p in self.state.separation.report():
                    if p["now_m"] is not None:
                        lines.append(f"separation {p['a']}-{p['b']}: {p['now_m']:.2f} m (least {p['min_m']:.2f} m)")
            if lines:
                self.status.content = "  \n".join(lines)
            k += 1
            self.updates += 1
            next_t += 1.0 / rate
            delay = next_t - time.monotonic()
            if delay < -1.0 / rate:
                next_t = time.monotonic()
            self._stop.wait(max(0.0, delay))

    def _draw(self, name: str, n: int, session, snap: dict, trail_s: float, trails: bool) -> str:
        """One vehicle's pose, trail (and the simulator's truth), active waypoint, plots; its status line."""
        pose = pose_of(snap)
        if pose is not None:                  # not tracked: the vehicle stays where it was last seen
            self.vehicles[name].position, self.vehicles[name].wxyz = pose
        COL = session.col      # the flying vehicle's log row
        ring = self.state.watcher.rings.get(name) if self.state.watcher is not None else None
        if trails and ring is not None:
            self._line(f"/trails/{name}", ring.track(trail_s), TRAIL_COLORS[n % len(TRAIL_COLORS)])
        if session.source == "sim":
            truth = pose_of(snap, TRUE_POSE)
            if truth is not None:
                if name not in self.truth:
                    self.truth[name] = self.server.scene.add_frame(f"/truth/{name}", axes_length=0.15,
                                                                   axes_radius=0.004)
                self.truth[name].position, self.truth[name].wxyz = truth
            if trails and ring is not None:
                self._line(f"/truth_trails/{name}", ring.track(trail_s, TRUE_POSE[:3]), (150, 150, 150))
        self._highlight(name, int(snap["wp_index"] or 0) if snap["fsm_state"] in (2, 3, 4) else -1)
        tail = session.history()[-PLOT_POINTS:] if name == self.plot_vehicle.value and trails else ()
        if len(tail) >= 2:
            t = tail[:, COL["t"]]
            self.plot_h.data = (t, tail[:, COL["mocap_z"]], tail[:, COL["cmd_z"]])
            self.plot_att.data = (t, np.degrees(tail[:, COL["est_roll"]]), np.degrees(tail[:, COL["est_pitch"]]))
        tracked = "tracked" if pose is not None else "**not tracked**"
        who = f"{name}: " if len(self.state.sessions) > 1 else ""
        return (f"{who}**{snap['fsm_state_name']}**, waypoint {int(snap['wp_index'] or 0)}, "
                f"battery {snap['battery_v'] or 0:.2f} V, t = {snap['t']:.1f} s, motion capture {tracked} "
                f"({snap.get('source')})")

    def _line(self, name: str, pts: np.ndarray, color) -> None:
        if len(pts) >= 2:
            self.server.scene.add_line_segments(name, points=np.stack([pts[:-1], pts[1:]], axis=1), colors=color,
                                                thickness=0.006)

