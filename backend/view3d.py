"""The live 3D view (viser, its own port): vehicle, trail, waypoints, plan, obstacles, lab, cameras, DOP isolines.

It reads the session's snapshot and history on its own thread at `view.update_hz`
and never touches the control loop.  Its panel shows the gains and guidance
source in force but offers no control: viser's port has no token, no lease and
no origin check (any client, any web page in the operator's browser, can send
GUI updates), so a change arriving from a client is undone and the operator is
pointed to the console, where the token and lease are checked.  The DOP
isoline slider only changes the picture; its recomputation runs on the view's
thread at most every ISO_MIN_PERIOD_S, however fast a client sends.
World frame W (x North, y West, z Up) is viser's frame as it is.

What it draws is what a real vehicle has: the vehicle at its motion-capture
pose (held where it was last tracked), its trail from the motion capture, the
height and the onboard attitude estimates in the plots.  The simulator's truth
is an extra overlay (a thin frame and a grey trail) only when the vehicle is
simulated (`session.source == "sim"`).
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from sim.guidance.waypoints import Waypoint
from sim.rotation import quat_from_euler, quat_from_rotmat

CAGE_RADIUS_M = 0.3
ROTOR_RADIUS_M = 0.1
ARM_M = 0.2
ISO_LEVELS = (1.5, 2.0, 3.0, 5.0, 8.0)
PLOT_EVERY = 6          # live plots refresh every 6th view update (5 Hz at 30 Hz)
PLOT_POINTS = 500       # the last 10 s of the 50 Hz history
ISO_MIN_PERIOD_S = 1.0
READ_ONLY = "read-only here: change gains and guidance in the console (token and control lease)"
MEASURED_POSE = ("mocap_x", "mocap_y", "mocap_z", "mocap_roll", "mocap_pitch", "mocap_yaw")
TRUE_POSE = ("true_x", "true_y", "true_z", "true_roll", "true_pitch", "true_yaw")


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


def contour_segments(xs, ys, values, level) -> np.ndarray:
    """Isoline segments (n, 2, 2) of a gridded field by marching squares (values NaN where untracked)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure()
    try:
        cs = plt.contour(xs, ys, values, levels=[level])
        segs = []
        for path in cs.allsegs[0]:
            if len(path) >= 2:
                segs.extend(zip(path[:-1], path[1:]))
        return np.array(segs, float).reshape(-1, 2, 2)
    finally:
        plt.close(fig)


class View3D:
    def __init__(self, state, host: str = "127.0.0.1", port: int = 8080):
        import viser

        self.state = state
        self.server = viser.ViserServer(host=host, port=port, label="Qball-X4", verbose=False)
        self.port = self.server.get_port()
        if port and self.port != port:
            # viser moves to the next free port; the console would then embed a stranger's page on `port`
            self.server.stop()
            raise ViewPortTaken(f"3D view port {port} is taken (by another program); free it, pass "
                                f"--viser-port, or --no-view")
        self._iso_request: tuple[float, bool] | None = None
        self.truth = None            # the simulator's true pose, drawn once the vehicle is simulated
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="view3d", daemon=True)
        self._gain_sliders: dict = {}
        self._suppress = False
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
        # the vehicle: a frame carrying the cage and four rotors (1 rear, 2 front, 3 left, 4 right)
        self.vehicle = sc.add_frame("/vehicle", axes_length=0.25, axes_radius=0.01)
        sc.add_icosphere("/vehicle/cage", radius=CAGE_RADIUS_M, color=(90, 90, 200), wireframe=True, subdivisions=2)
        for i, (x, y) in enumerate(((-ARM_M, 0), (ARM_M, 0), (0, ARM_M), (0, -ARM_M)), start=1):
            sc.add_cylinder(f"/vehicle/rotor{i}", radius=ROTOR_RADIUS_M, height=0.01,
                            color=(220, 60, 60) if i == 2 else (60, 60, 60), position=(x, y, 0.02))
        self._cameras()

    def _cameras(self):
        """The Optitrack cameras as frusta with their FOV (configs/cameras/aseil.yaml)."""
        from sim.dop.cameras import CameraArray
        from sim.dop.config import load_camera_file

        cams = CameraArray.from_config(load_camera_file())
        self._cams = cams
        for i in range(len(cams)):
            # R_world_from_camera with the optical axis along the camera's +z, as viser's frustum expects
            self.server.scene.add_camera_frustum(
                f"/cameras/{cams.names[i]}", fov=2 * math.atan(cams.tan_half_v[i]),
                aspect=float(cams.tan_half_h[i] / cams.tan_half_v[i]), scale=0.25, color=(200, 140, 20),
                wxyz=tuple(float(v) for v in quat_from_rotmat(np.asarray(cams.rotations[i], float))), position=tuple(cams.positions[i]))
            self.server.scene.add_label(f"/cameras/{cams.names[i]}/label", f"cam {cams.names[i]}")

    def show_mission(self, waypoints: list[Waypoint]):
        sc = self.server.scene
        for h in getattr(self, "_wp_handles", []):
            h.remove()
        self._waypoints = list(waypoints)
        self._wp_handles = [self._waypoint(i, w, active=False) for i, w in enumerate(waypoints)]
        self._active_wp = -1
        if len(waypoints) >= 2:
            pts = np.array([[w.x_m, w.y_m, w.height_m] for w in waypoints])
            sc.add_line_segments("/mission/path", points=np.stack([pts[:-1], pts[1:]], axis=1),
                                 colors=(30, 120, 220), thickness=0.01)

    def _waypoint(self, i: int, w: Waypoint, active: bool):
        return self.server.scene.add_icosphere(
            f"/mission/wp{i}", radius=0.07 if active else 0.05, color=(250, 170, 0) if active else (30, 120, 220),
            position=(w.x_m, w.y_m, w.height_m))

    def _highlight(self, wp: int):
        """The active waypoint in amber, the others in blue."""
        if wp == getattr(self, "_active_wp", -1) or not getattr(self, "_waypoints", None):
            return
        for i in (self._active_wp, wp):
            if 0 <= i < len(self._waypoints):
                self._wp_handles[i].remove()
                self._wp_handles[i] = self._waypoint(i, self._waypoints[i], active=(i == wp))
        self._active_wp = wp

    def show_plan(self, positions: np.ndarray, obstacles: list[dict]):
        sc = self.server.scene
        pts = np.asarray(positions)[:: max(1, len(positions) // 400)]
        if len(pts) >= 2:
            sc.add_line_segments("/plan/path", points=np.stack([pts[:-1], pts[1:]], axis=1),
                                 colors=(230, 120, 20), thickness=0.015)
        for i, ob in enumerate(obstacles):
            kind, c = ob.get("type"), ob.get("center_m")
            if kind == "cylinder":
                lo, hi = ob.get("z_range_m") or (0.0, self.state.settings.view.lab_bounds_m.z[1])
                sc.add_cylinder(f"/plan/obstacle{i}", radius=float(ob["radius_m"]), height=hi - lo,
                                color=(200, 50, 50), opacity=0.5, position=(c[0], c[1], (lo + hi) / 2))
            elif kind == "sphere":
                sc.add_icosphere(f"/plan/obstacle{i}", radius=float(ob["radius_m"]), color=(200, 50, 50),
                                 opacity=0.5, position=tuple(c))
            elif kind == "box":
                sc.add_box(f"/plan/obstacle{i}", dimensions=tuple(ob["size_m"]), color=(200, 50, 50), opacity=0.5,
                           wxyz=_quat_wxyz(0.0, 0.0, math.radians(ob.get("yaw_deg", 0.0))), position=tuple(c))

    def show_isolines(self, height: float, ideal: bool = False):
        """PDOP isolines (levels ISO_LEVELS) at this height over the lab, drawn in the plane z = height."""
        from sim.dop.maps import dop_map

        v = self.state.settings.view.lab_bounds_m
        xs = np.linspace(v.x[0], v.x[1], 61)
        ys = np.linspace(v.y[0], v.y[1], 41)
        pdop = dop_map(self._cams, xs, ys, height, ideal=ideal).result.pdop
        for h in getattr(self, "_iso", []):
            h.remove()
        self._iso = []
        for k, level in enumerate(ISO_LEVELS):
            segs = contour_segments(xs, ys, np.where(np.isfinite(pdop), pdop, 99.0), level)
            if len(segs):
                pts = np.concatenate([segs, np.full((len(segs), 2, 1), height)], axis=2)
                shade = int(255 * k / len(ISO_LEVELS))
                self._iso.append(self.server.scene.add_line_segments(
                    f"/dop/iso{k}", points=pts, colors=(shade, 40, 255 - shade), thickness=0.01))

    # ------------------------------------------------------------ GUI
    def _build_gui(self):
        gui = self.server.gui
        with gui.add_folder("Gains (in force)"):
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
        with gui.add_folder("Guidance"):
            dd = gui.add_dropdown("source", ["state machine", "trajectory"], initial_value="state machine",
                                  disabled=True)
            self._guidance = dd
            dd.on_update(self._on_guidance)
        with gui.add_folder("DOP isolines"):
            self.iso_height = gui.add_slider("height (m)", min=0.2, max=2.5, step=0.1, initial_value=1.2)
            self.iso_ideal = gui.add_checkbox("ignore FOV (ideal)", False)
            self.iso_height.on_update(self._on_iso)
            self.iso_ideal.on_update(self._on_iso)
        with gui.add_folder("Status"):
            self.status = gui.add_markdown("")
        from viser import uplot
        with gui.add_folder("Live plots"):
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

    def _on_iso(self, _event):
        h = float(self.iso_height.value)
        if not (math.isfinite(h) and 0.2 <= h <= 2.5):
            return
        self._iso_request = (h, bool(self.iso_ideal.value))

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
    def start(self):
        self._thread.start()
        self.show_isolines(1.2)

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self.server.stop()

    def _run(self):
        period = 1.0 / self.state.settings.view.update_hz
        trail_n = int(self.state.settings.view.trail_s * 50)
        k = 0
        iso_at = 0.0
        while not self._stop.is_set():
            if self._iso_request is not None and time.monotonic() - iso_at >= ISO_MIN_PERIOD_S:
                (h, ideal), self._iso_request = self._iso_request, None
                iso_at = time.monotonic()
                self.show_isolines(h, ideal)
            snap = self.state.session.snapshot()
            if snap:
                self._draw(snap, trail_n, k)
                k += 1
            time.sleep(period)

    def _draw(self, snap: dict, trail_n: int, k: int) -> None:
        session = self.state.session
        pose = pose_of(snap)
        if pose is not None:                  # not tracked: the vehicle stays where it was last seen
            self.vehicle.position, self.vehicle.wxyz = pose
        COL = session.col      # the flying vehicle's log row
        h = session.history()[-trail_n:]
        self._line("/trail", track_of(h, COL), (20, 160, 160))
        if session.source == "sim":
            truth = pose_of(snap, TRUE_POSE)
            if truth is not None:
                if self.truth is None:
                    self.truth = self.server.scene.add_frame("/truth", axes_length=0.15, axes_radius=0.004)
                self.truth.position, self.truth.wxyz = truth
            self._line("/truth_trail", track_of(h, COL, TRUE_POSE), (150, 150, 150))
        tracked = "tracked" if pose is not None else "**not tracked**"
        self.status.content = (f"**{snap['fsm_state_name']}**, waypoint {int(snap['wp_index'] or 0)}  \n"
                               f"battery {snap['battery_v'] or 0:.2f} V, t = {snap['t']:.1f} s, motion capture "
                               f"{tracked} ({snap.get('source')})")
        self._highlight(int(snap["wp_index"] or 0) if snap["fsm_state"] in (2, 3, 4) else -1)
        if k % PLOT_EVERY == 0 and len(h) >= 2:
            tail = h[-PLOT_POINTS:]
            t = tail[:, COL["t"]]
            self.plot_h.data = (t, tail[:, COL["mocap_z"]], tail[:, COL["cmd_z"]])
            self.plot_att.data = (t, np.degrees(tail[:, COL["est_roll"]]), np.degrees(tail[:, COL["est_pitch"]]))

    def _line(self, name: str, pts: np.ndarray, color) -> None:
        if len(pts) >= 2:
            self.server.scene.add_line_segments(name, points=np.stack([pts[:-1], pts[1:]], axis=1), colors=color,
                                                thickness=0.006)

