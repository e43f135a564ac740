"""Viewer scenes for trajectories: ``kind = "arm"`` (Franka), ``"path"`` (2-D paths in a room), ``"pose"`` /
``"motion"`` (body meshes). Each has a case slider, a frame slider with play, and a denoising-step slider when the
file holds ``trajectory``."""

from __future__ import annotations

import mujoco
import numpy as np
import viser

from sdjax.viz import assets
from sdjax.viz._grasp_scene import wxyz

PATH_RGB = (30, 110, 230)
GOAL_RGB = (230, 60, 40)
START_RGB = (40, 170, 70)
BODY_RGB = (150, 170, 230)


def _scene_cloud(data: dict, e: int):
    """(points (N, 3), colours (N, 3) uint8) of case ``e``, or None."""
    if "scene_points" not in data:
        return None
    p = np.asarray(data["scene_points"])
    p = p[e] if p.ndim == 3 else p
    if "scene_colors" in data:
        c = np.asarray(data["scene_colors"])
        c = c[e] if c.ndim == 3 else c
        c = (c * 255 if c.dtype.kind == "f" and c.max() <= 1.0 else c).astype(np.uint8)
    else:
        z = p[:, 2]
        g = ((z - z.min()) / max(np.ptp(z), 1e-9) * 120 + 100).astype(np.uint8)
        c = np.stack([g, g, g], axis=-1)
    return p.astype(np.float32), c


class _TrajScene:
    """Common GUI: case slider, frame slider + play, denoising-step slider. Subclasses draw."""

    key = "qpos"  # the array (E, T, ...) holding the trajectories

    def __init__(self, server: viser.ViserServer, data: dict):
        self.server, self.data = server, data
        arr = np.asarray(data[self.key])
        self.n_cases = int(arr.shape[0])
        self.n_frames = int(arr.shape[1]) if self.has_time else 1
        self.n_steps = int(data["trajectory"].shape[1]) if "trajectory" in data else 1
        gui = server.gui
        self.gui_case = gui.add_slider("case", 0, max(self.n_cases - 1, 1), 1, 0, disabled=self.n_cases < 2)
        self.gui_frame = self.gui_play = self.gui_step = None
        if self.n_frames > 1:
            self.gui_frame = gui.add_slider("frame", 0, self.n_frames - 1, 1, 0)
            self.gui_play = gui.add_checkbox("play", False)
        if self.n_steps > 1:
            self.gui_step = gui.add_slider("denoising step", 0, self.n_steps - 1, 1, self.n_steps - 1)
        self.gui_info = gui.add_markdown("")
        self._case = None
        for h in (self.gui_case, self.gui_frame, self.gui_step):
            if h is not None:
                h.on_update(lambda _: self.update())

    has_time = True

    def case(self) -> int:
        return min(int(self.gui_case.value), self.n_cases - 1)

    def frame(self) -> int:
        return 0 if self.gui_frame is None else int(self.gui_frame.value)

    def states(self, e: int) -> np.ndarray:
        """The (T, ...) trajectory of case ``e`` at the selected denoising step."""
        if self.gui_step is not None and int(self.gui_step.value) != self.n_steps - 1:
            return np.asarray(self.data["trajectory"][e, int(self.gui_step.value)])
        return np.asarray(self.data[self.key][e])

    def tick(self) -> None:
        if self.gui_play is not None and self.gui_play.value:
            self.gui_frame.value = (int(self.gui_frame.value) + 1) % self.n_frames

    def update(self) -> None:
        e = self.case()
        if e != self._case:
            self.draw_case(e)
            self._case = e
        self.draw_frame(e, self.states(e), self.frame())
        lines = [f"**case {e}** / {self.n_cases}"]
        if "scene_id" in self.data:
            lines.append(f"scene: {self.data['scene_id'][e]}")
        if self.gui_frame is not None:
            lines.append(f"frame {self.frame()} / {self.n_frames - 1}")
        if self.gui_step is not None:
            lines.append(f"step {int(self.gui_step.value)} / {self.n_steps - 1}")
        self.gui_info.content = "  \n".join(lines)

    point_size = 0.02  # m

    def draw_case(self, e: int) -> None:
        cloud = _scene_cloud(self.data, e)
        if cloud is not None:
            self.server.scene.add_point_cloud("/scene", cloud[0], cloud[1], point_size=self.point_size)

    def draw_frame(self, e: int, states: np.ndarray, t: int) -> None:
        raise NotImplementedError


class ArmScene(_TrajScene):
    """The Franka Panda posed at each frame of ``qpos`` (E, T, 7), the end-effector trace and the goal."""

    key = "qpos"
    point_size = 0.008  # tabletop scenes are ~1 m across

    def __init__(self, server, data):
        self.arm = assets.arm_geometry()
        self._mjdata = mujoco.MjData(self.arm.model)
        super().__init__(server, data)
        self.nodes = [
            server.scene.add_mesh_simple(
                f"/arm/{gm.name}", gm.vertices.astype(np.float32), gm.faces.astype(np.uint32),
                color=tuple(int(c) for c in np.clip(gm.rgba[:3] * 255, 0, 255)),
            )
            for gm in self.arm.meshes
        ]
        server.initial_camera.look_at = (0.3, 0.0, 0.4)
        server.initial_camera.position = (1.8, -1.4, 1.2)
        self.update()

    def ee_trace(self, states: np.ndarray) -> np.ndarray:
        """(T, 3) world position of the last link for each frame."""
        out = []
        for q in states:
            self._mjdata.qpos[:] = self.arm.model_qpos(q)
            mujoco.mj_kinematics(self.arm.model, self._mjdata)
            out.append(np.array(self._mjdata.xpos[-1]))
        return np.asarray(out)

    def draw_case(self, e):
        super().draw_case(e)
        if "goal" in self.data:
            self.server.scene.add_icosphere("/goal", radius=0.03, color=GOAL_RGB, position=tuple(self.data["goal"][e]))

    def draw_frame(self, e, states, t):
        pos, mat = self.arm.geom_poses(states[t], self._mjdata)
        tr = self.ee_trace(states)
        with self.server.atomic():
            for node, p, R in zip(self.nodes, pos, mat):
                node.position = p
                node.wxyz = wxyz(R)
            if len(tr) > 1:
                seg = np.stack([tr[:-1], tr[1:]], axis=1).astype(np.float32)
                self.server.scene.add_line_segments("/ee_trace", seg, colors=PATH_RGB, thickness=3.0, thickness_units="screen")


def _path_z(data: dict, xy: np.ndarray) -> np.ndarray:
    if "height" in data and "height_bounds" in data:
        h = np.asarray(data["height"], np.float64)
        x0, x1, y0, y1 = (float(v) for v in data["height_bounds"])
        ix = np.clip(((xy[:, 0] - x0) / (x1 - x0) * (h.shape[1] - 1)).round().astype(int), 0, h.shape[1] - 1)
        iy = np.clip(((xy[:, 1] - y0) / (y1 - y0) * (h.shape[0] - 1)).round().astype(int), 0, h.shape[0] - 1)
        return h[iy, ix] + 0.05
    return np.full(len(xy), 0.05)


class PathScene(_TrajScene):
    """Paths (E, T, 2) drawn over the scene cloud, with start / goal markers and a moving agent."""

    key = "path"

    def __init__(self, server, data):
        super().__init__(server, data)
        p = np.asarray(data["path"]).reshape(-1, 2)
        c = p.mean(axis=0)
        span = float(np.ptp(p, axis=0).max()) + 2.0
        server.initial_camera.look_at = (float(c[0]), float(c[1]), 0.0)
        server.initial_camera.position = (float(c[0]), float(c[1]) - 0.6 * span, 1.0 * span)
        self.update()

    def draw_frame(self, e, states, t):
        xy = np.asarray(states, np.float64)
        p3 = np.concatenate([xy, _path_z(self.data, xy)[:, None]], axis=1).astype(np.float32)
        with self.server.atomic():
            if len(p3) > 1:
                seg = np.stack([p3[:-1], p3[1:]], axis=1)
                self.server.scene.add_line_segments("/path", seg, colors=PATH_RGB, thickness=4.0, thickness_units="screen")
            start = self.data["start"][e] if "start" in self.data else xy[0]
            goal = self.data["goal"][e] if "goal" in self.data else xy[-1]
            for name, pt, col in (("/start", start, START_RGB), ("/goal", goal, GOAL_RGB)):
                z = float(_path_z(self.data, np.asarray(pt, np.float64)[None, :2])[0])
                self.server.scene.add_icosphere(name, radius=0.08, color=col, position=(float(pt[0]), float(pt[1]), z))
            self.server.scene.add_icosphere("/agent", radius=0.06, color=(250, 200, 0), position=tuple(p3[t]))


class BodyScene(_TrajScene):
    """Body meshes: ``vertices`` (E, V, 3) poses or (E, T, V, 3) motions, shared ``faces``."""

    key = "vertices"
    point_size = 0.015

    def __init__(self, server, data):
        self.has_time = str(data["kind"]) == "motion"
        super().__init__(server, data)
        v = np.asarray(data["vertices"][0]).reshape(-1, 3)  # the first case's body
        c = v.mean(axis=0)
        server.initial_camera.look_at = tuple(float(x) for x in c)
        # without a scene, close to the body; in a room, from above the walls (they would hide a low camera)
        size = max(float(np.ptp(v, axis=0).max()), 0.5)
        off = np.array([0.9, -1.9, 2.7]) if "scene_points" in data else size * np.array([1.1, -1.1, 0.6])
        server.initial_camera.position = tuple(float(x) for x in c + off)
        self.update()

    def states(self, e):
        s = super().states(e)
        return s if self.has_time else s[None]

    def draw_frame(self, e, states, t):
        self.server.scene.add_mesh_simple(
            "/body", np.asarray(states[t], np.float32), np.asarray(self.data["faces"], np.uint32), color=BODY_RGB
        )
