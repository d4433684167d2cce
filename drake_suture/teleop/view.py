"""The teleoperation page: what Meshcat shows beyond the arms and the needle.

The jaws' ghosts at the optimizer's grasp z* and at the grasp the jaws would take now, the
guidance force arrow at the handle and again at the jaws (eq. 18's forward map, where the
person looks), the hand target, and in the page's controls the cost H, the phase and the
achieved real-time rate. Only what changed is sent: every message costs the Meshcat thread
time on the machine's shared cores.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from pydrake.math import RigidTransform

from drake_suture.kinematics.spatial import homogeneous
from drake_suture.systems.mapping import forward_map

#: The jaws' ghost: two plates along the approach axis x_e, either side of the needle (±z_e).
_JAW = (0.008, 0.0016, 0.0008)  # box extents [m] along x_e, y_e, z_e
_GHOST = {"zstar": (0.1, 0.85, 0.2, 0.35), "current": (0.2, 0.45, 1.0, 0.3)}


def _gripper_side(points: np.ndarray, mapping) -> np.ndarray:
    """Where eq. (18)'s forward map puts MTM-side world points (3, N) on the PSM side (3, N)."""
    X = np.tile(np.eye(4), (points.shape[1], 1, 1))
    X[:, :3, 3] = points.T
    return forward_map(X, mapping)[:, :3, 3].T


class PageView:
    """What the page shows beyond the arms and needle: the jaws' ghosts at z* and at the
    current grasp, the guidance force arrow at the handle and at the jaws, the hand target,
    and the cost H, the phase and the achieved real-time rate (Meshcat controls). Updated at
    ~30 Hz."""

    @staticmethod
    def add_controls(meshcat, guidance: bool) -> tuple:
        """The numbers and the status line, below the key map in the page's controls (the
        status is a button whose label is replaced when it changes: it stays last).
        Returns the status labels shown."""
        status = (f"reach | guidance {'on' if guidance else 'off'} | slow",)
        meshcat.AddSlider("H(grasp now)", 0.0, 1e3, 1e-3, 0.0)
        meshcat.AddSlider("H(z*)", 0.0, 1e3, 1e-3, 0.0)
        meshcat.AddSlider("guidance force [N]", 0.0, 50.0, 0.01, 0.0)
        meshcat.AddSlider("real-time rate", 0.0, 5.0, 0.01, 1.0)
        for label in status:
            meshcat.AddButton(label)
        return status

    def __init__(self, meshcat, b, hand, radius: float, mapping, status: tuple):
        from pydrake.geometry import Box, Rgba, Sphere

        self.m, self.b, self.hand, self.radius = meshcat, b, hand, radius
        for name, rgba in _GHOST.items():
            for side in (+1, -1):
                meshcat.SetObject(f"/teleop/{name}/jaw{side:+d}", Box(*_JAW), Rgba(*rgba))
                meshcat.SetTransform(f"/teleop/{name}/jaw{side:+d}", RigidTransform(
                    [-_JAW[0] / 2, 0.0, side * 0.0012]))
            meshcat.SetProperty(f"/teleop/{name}", "visible", False)
        meshcat.SetObject("/teleop/target", Sphere(0.004), Rgba(1.0, 0.6, 0.1, 0.5))
        meshcat.SetObject("/teleop/target_at_jaws", Sphere(0.002), Rgba(1.0, 0.6, 0.1, 0.6))
        self._status = status
        self._mapping = mapping
        self._sent = {}
        self._calls = 0
        from drake_suture.kinematics.grasp import GraspProblem

        sc = b.scenario
        self._problem = GraspProblem(sc.resolved_scene(), sc.num_samples, sc.lam, sc.joint_limits())
        self._window = deque(maxlen=60)
        self.rate = None
        self.min_rate = None
        suture = b.suture
        self._ports = {name: suture.GetOutputPort(name) for name in (
            "grasp", "cost", "rendered_wrench", "phase", "grasp_check", "mtm_handle_pose", "jaws")}
        self._suture_context = suture.GetMyContextFromRoot(b.context)
        self._hand_context = hand.GetMyContextFromRoot(b.context)

    def _eval(self, name):
        return self._ports[name].Eval(self._suture_context)

    def _changed(self, key, value) -> bool:
        """Whether ``value`` differs from what was last sent under ``key`` (then remembered):
        every message costs the Meshcat thread time on the two shared cores."""
        if self._sent.get(key) == value:
            return False
        self._sent[key] = value
        return True

    def _slider(self, name: str, value: float, digits: int) -> None:
        value = round(value, digits)
        if self._changed(name, value):
            self.m.SetSliderValue(name, value)

    def _pose(self, path: str, X: np.ndarray) -> None:
        if self._changed(path, tuple(np.round(X[:3, :4], 5).ravel())):
            self.m.SetTransform(path, RigidTransform(X))

    def _visible(self, path: str, visible: bool) -> None:
        if self._changed(path + ":visible", visible):
            self.m.SetProperty(path, "visible", visible)

    def update(self, t: float) -> None:
        """The page at this tick: poses every call (~30 Hz), the arrows, the numbers and the
        status every third (~10 Hz); only what changed is sent."""
        from pydrake.geometry import Rgba

        from drake_suture.kinematics.needle import grasp_transform
        from drake_suture.systems.supervisor import PHASES, REACH

        m = self.m
        self._calls += 1
        slow = self._calls % 3 == 1
        now = time.perf_counter()
        self._window.append((now, t))
        phase = int(self._eval("phase")[0])
        reach = phase == REACH
        X_WN = self.b.plant.EvalBodyPoseInWorld(self.b.plant_context, self.b.needle.body).GetAsMatrix4()
        z = np.asarray(self._eval("grasp"))
        show_z = bool(reach and np.all(np.isfinite(z)))
        if show_z:
            self._pose("/teleop/zstar", X_WN @ grasp_transform(np.clip(z, [0, -np.pi / 2], [1, np.pi / 2]), self.radius))
        self._visible("/teleop/zstar", show_z)
        check = np.asarray(self._eval("grasp_check"))
        z_now = np.clip(check[4:6], [0, -np.pi / 2], [1, np.pi / 2]) if reach and np.all(np.isfinite(check[4:6])) else None
        if z_now is not None:
            self._pose("/teleop/current", X_WN @ grasp_transform(z_now, self.radius))
            self._visible("/teleop/current", True)
        elif not reach:
            self._visible("/teleop/current", False)
        X_t = self.hand.GetOutputPort("target_pose").Eval(self._hand_context).GetAsMatrix4()
        self._pose("/teleop/target", X_t)
        self._pose("/teleop/target_at_jaws", homogeneous(np.eye(3), _gripper_side(X_t[:3, 3:], self._mapping)[:, 0]))
        if not slow:
            return
        if len(self._window) >= 2 and self._window[-1][0] - self._window[0][0] > 0.5:
            (w0, t0), (w1, t1) = self._window[0], self._window[-1]
            self.rate = (t1 - t0) / (w1 - w0)
            if len(self._window) == self._window.maxlen:
                self.min_rate = self.rate if self.min_rate is None else min(self.min_rate, self.rate)
            self._slider("real-time rate", self.rate, 2)
            m.SetRealtimeRate(self.rate)
        cost = float(self._eval("cost")[0])
        if math.isfinite(cost):
            self._slider("H(z*)", cost, 3)
        if z_now is not None:  # H of the grasp the jaws would take now
            now_cost = self._problem.evaluate(z_now, gradient=False).cost
            self._slider("H(grasp now)", now_cost if math.isfinite(now_cost) else 1e3, 3)
        f = np.asarray(self._eval("rendered_wrench"))[:3]
        fn = float(np.linalg.norm(f))
        self._slider("guidance force [N]", fn, 2)
        if self._changed("force", tuple(np.round(f, 2))):
            p = self._eval("mtm_handle_pose").translation()
            tip = p + 0.005 * f  # 5 mm per N
            if fn > 1e-3:
                u = f / fn
                side = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
                side *= 0.3 * 0.005 * fn / np.linalg.norm(side)
                back = tip - 0.4 * 0.005 * f
                pts = np.column_stack([p, tip, back + side, tip, back - side])
            else:
                pts = np.column_stack([p, p])
            m.SetLine("/teleop/guidance_force", pts, 3.0, Rgba(0.9, 0.1, 0.1, 1.0))
            # the same arrow on the PSM side (eq. 18's map), where the person looks
            m.SetLine("/teleop/guidance_force_at_jaws", _gripper_side(pts, self._mapping), 3.0, Rgba(0.9, 0.1, 0.1, 1.0))
        behind = self.rate is not None and self.rate < 0.95
        status = (f"{PHASES[phase]} | guidance {'on' if self.hand.guidance_on(self._hand_context) else 'off'}"
                  f" | {'fast' if self.hand.fast(self._hand_context) else 'slow'}",)
        if not self.hand.present(self._hand_context):
            status += ("AWAY from the console (P): no guidance, the PSM holds",)
        if self._eval("jaws")[0] > 0.5:
            status += ("the jaws closed on nothing: release Space, pinch again on the needle",)
        if behind:
            status += (f"BEHIND REAL TIME: {0.1 * math.floor(10 * self.rate):.1f}x",)
        if status != self._status:
            for label in self._status:
                m.DeleteButton(label)
            for label in status:
                m.AddButton(label)
            self._status = status


__all__ = ["PageView"]
