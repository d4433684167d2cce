"""The teleoperation page: what Meshcat shows beyond the arms and the needle.

The jaws' ghosts at the optimizer's grasp z* and at the grasp the jaws would take now (that
one turns yellow while the jaws are within the grasp tolerances: closing now grasps), the
guidance force arrow at the handle and again at the jaws (eq. 18's forward map, where the
person looks), the hand target, and in the page's controls the cost H, the guidance force
and the achieved real-time rate. The camera starts framed on the jaws and the grasp they are
led to, and its target follows the work (the jaws and z* in the reach, the jaws after).

The page's status line (:mod:`drake_suture.teleop.page`) gets what to do next in each phase,
what a pinch outside the tolerances missed by, and the verdict at the end. Only what changed
is sent to Meshcat: every message costs its thread time on the machine's shared cores.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from pydrake.math import RigidTransform

from drake_suture.kinematics.psm import JAW_GAP, JAW_LENGTH, JAW_THICKNESS, JAW_WIDTH
from drake_suture.kinematics.spatial import homogeneous
from drake_suture.systems.mapping import forward_map

#: The jaws' ghost: the instrument's two jaws (the model's plates) in F_e: along the approach
#: axis x_e from the pivot to the tips (centred on the grasp point), either side of the needle (±z_e).
_JAW = (JAW_LENGTH, JAW_WIDTH, JAW_THICKNESS)  # box extents [m] along x_e, y_e, z_e
_JAW_OFFSET = (JAW_GAP + JAW_THICKNESS) / 2
_GHOST = {"zstar": (0.1, 0.85, 0.2, 0.4), "current": (0.2, 0.45, 1.0, 0.35)}
#: The current grasp's ghost while the jaws are within the grasp tolerances.
_READY = (1.0, 0.88, 0.1, 0.7)
#: The camera: its distance over the span of the work it frames, and the least distance [m].
_FRAME, _NEAREST = 1.2, 0.05
#: The camera's target follows the work once it has moved this far from it [m].
_FOLLOW = 0.004
#: How long a missed pinch's message stays on the status line [s, simulated].
_MISS_SHOWN = 4.0


def _gripper_side(points: np.ndarray, mapping) -> np.ndarray:
    """Where eq. (18)'s forward map puts MTM-side world points (3, N) on the PSM side (3, N)."""
    X = np.tile(np.eye(4), (points.shape[1], 1, 1))
    X[:, :3, 3] = points.T
    return forward_map(X, mapping)[:, :3, 3].T


class PageView:
    """What the page shows beyond the arms and needle: the jaws' ghosts at z* and at the
    current grasp, the guidance force arrow at the handle and at the jaws, the hand target,
    the cost H, the guidance force and the achieved real-time rate (Meshcat controls), the
    camera, and the status line of the page (``page``, a
    :class:`~drake_suture.teleop.page.PageServer`, or None). Updated at ~30 Hz."""

    #: The start button's label (a Meshcat key binding on Enter: the page is ready when it works).
    START = "Enter: start"

    @staticmethod
    def add_controls(meshcat) -> None:
        """The numbers, below the key map in the page's controls."""
        meshcat.AddSlider("H(grasp now)", 0.0, 1e3, 1e-3, 0.0)
        meshcat.AddSlider("H(z*)", 0.0, 1e3, 1e-3, 0.0)
        meshcat.AddSlider("guidance force [N]", 0.0, 50.0, 0.01, 0.0)
        meshcat.AddSlider("real-time rate", 0.0, 5.0, 0.01, 1.0)

    def __init__(self, meshcat, b, hand, radius: float, mapping, page=None):
        from pydrake.geometry import Box, Rgba, Sphere

        self.m, self.b, self.hand, self.radius, self.page = meshcat, b, hand, radius, page
        for name, rgba in _GHOST.items():
            for side in (+1, -1):
                meshcat.SetObject(f"/teleop/{name}/jaw{side:+d}", Box(*_JAW), Rgba(*rgba))
                meshcat.SetTransform(f"/teleop/{name}/jaw{side:+d}", RigidTransform([0.0, 0.0, side * _JAW_OFFSET]))
            meshcat.SetProperty(f"/teleop/{name}", "visible", False)
        meshcat.SetObject("/teleop/target", Sphere(0.004), Rgba(1.0, 0.6, 0.1, 0.5))
        meshcat.SetObject("/teleop/target_at_jaws", Sphere(0.002), Rgba(1.0, 0.6, 0.1, 0.6))
        self._mapping = mapping
        self._sent = {}
        self._calls = 0
        from drake_suture.kinematics.grasp import GraspProblem

        sc = b.scenario
        self._problem = GraspProblem(sc.resolved_scene(), sc.num_samples, sc.lam, sc.joint_limits())
        self._tol = (sc.grasp_position_tolerance, sc.grasp_angle_tolerance, sc.grasp_speed_tolerance)
        self._force_limit = float(sc.wrench_limits.max_force)
        self._window = deque(maxlen=60)
        self.rate = None
        self.min_rate = None
        suture = b.suture
        self._ports = {name: suture.GetOutputPort(name) for name in (
            "grasp", "cost", "rendered_wrench", "phase", "grasp_check", "mtm_handle_pose", "jaws")}
        self._suture_context = suture.GetMyContextFromRoot(b.context)
        self._hand_context = hand.GetMyContextFromRoot(b.context)
        self._gripper = b.plant.GetFrameByName("gripper")
        self._camera_target = None
        self._misses, self._empty = 0, False  # the jaws' closes on nothing so far; closed on nothing now
        self._missed = None    # (t, e_p, e_a, v) of the last pinch that closed on nothing
        self.state = {}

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

    def _colour(self, name: str, rgba) -> None:
        if self._changed(f"/teleop/{name}:colour", tuple(rgba)):
            for side in (+1, -1):
                self.m.SetProperty(f"/teleop/{name}/jaw{side:+d}/<object>", "color", list(rgba))

    def _work(self) -> np.ndarray:
        """Where the work is: the jaws and, in the reach, the grasp they are led to (z*)."""
        from drake_suture.kinematics.needle import grasp_transform
        from drake_suture.systems.supervisor import REACH

        p_jaws = self._gripper.CalcPoseInWorld(self.b.plant_context).translation()
        z = np.asarray(self._eval("grasp"))
        if int(self._eval("phase")[0]) != REACH or not np.all(np.isfinite(z)):
            return np.stack([p_jaws])
        X_WN = self.b.plant.EvalBodyPoseInWorld(self.b.plant_context, self.b.needle.body).GetAsMatrix4()
        p_z = (X_WN @ grasp_transform(np.clip(z, [0, -np.pi / 2], [1, np.pi / 2]), self.radius))[:3, 3]
        return np.stack([p_jaws, p_z])

    def frame_camera(self) -> None:
        """The camera framed on the jaws and z*: looking at their midpoint from above and the
        side, from _FRAME times their distance (at least _NEAREST), so that both fill the view."""
        pts = self._work()
        centre = pts.mean(axis=0)
        span = float(np.max(np.linalg.norm(pts - centre, axis=1))) * 2
        view = np.array([0.9, 0.3, 0.5])  # from +x, above: the shaft, the wrist, the jaws and the needle's end in profile
        distance = max(_NEAREST, _FRAME * span)
        self.m.SetCameraPose(camera_in_world=centre + distance * view / np.linalg.norm(view), target_in_world=centre)
        self._camera_target = centre

    def _follow(self) -> None:
        """The camera's target follows the work (the person's orbit and zoom are theirs)."""
        centre = self._work().mean(axis=0)
        if self._camera_target is None or np.linalg.norm(centre - self._camera_target) > _FOLLOW:
            self.m.SetCameraTarget(centre)
            self._camera_target = centre

    def publish(self, state: dict) -> None:
        """The page's status line (see :mod:`drake_suture.teleop.page`)."""
        self.state = state
        if self.page is not None:
            self.page.publish(state)

    def waiting(self) -> None:
        self.publish({"kind": "waiting", "status": "Press Enter to start (the simulation waits for you)",
                      "detail": "the key map is in the controls (top right); Space closes the gripper", "level": "info",
                      "start_control": self.START, "t": 0.0, "force_n": 0.0, "force_limit_n": self._force_limit})

    def finish(self, summary: dict) -> None:
        """The verdict and its reason on the status line: the session's last state."""
        outcome, reason = summary["outcome"], summary.get("outcome_reason")
        tel = summary.get("teleop", {})
        self.publish({"kind": "ended", "level": "ok" if outcome == "completed" else "fail",
                      "status": f"Verdict: {outcome}" + (f" ({reason})" if reason else "") + " \u2014 "
                                + summary.get("outcome_detail", ""),
                      "detail": f"the session ended ({tel.get('ended_by', 'done').replace('_', ' ')}) at t = "
                                f"{tel.get('ended_at_s') or 0.0:.2f} s; its files are written",
                      "outcome": outcome, "outcome_reason": reason, "t": tel.get("ended_at_s"),
                      "force_n": 0.0, "force_limit_n": self._force_limit})

    def _pinch_check(self, t: float, check: np.ndarray, reach: bool) -> None:
        """A pinch that closed the jaws on nothing (the supervisor's ``jaws`` count went up):
        what it missed by is the grasp check's errors at this look, within 35 ms of it."""
        jaws = np.asarray(self._eval("jaws"))
        misses = int(jaws[1])
        if misses > self._misses and reach and np.all(np.isfinite(check[:3])):
            self._missed = (t, *map(float, check[:3]))
        self._misses = misses
        self._empty = bool(jaws[0] > 0.5)

    def _status(self, t: float, phase: int, ready: bool) -> tuple[str, str]:
        from drake_suture.systems.supervisor import ALIGN, NO_GRASP, REACH, SETTLE, STITCH

        if not self.hand.present(self._hand_context):
            return "Away from the console: no guidance, the PSM holds (P: back at the console)", "warn"
        if phase == REACH:
            missed = self._missed is not None and (self._empty or t - self._missed[0] < _MISS_SHOWN)
            if ready and not self._empty:
                return "Close the gripper: Space (the jaws are within the grasp tolerances)", "ready"
            if missed:
                _, e_p, e_a, v = self._missed
                tp, ta, tv = self._tol
                parts = [f"{1e3 * e_p:.1f} mm from the needle (tolerance {1e3 * tp:.1f} mm)",
                         f"{e_a:.2f} rad off its angle (tolerance {ta:.2f} rad)",
                         f"moving at {1e3 * v:.0f} mm/s (tolerance {1e3 * tv:.0f} mm/s)"]
                then = "Release Space, move closer, pinch again" if self._empty else "Move closer, then Space"
                return "The pinch missed, the jaws closed on nothing: " + "; ".join(parts) + f". {then}", "warn"
            if self._empty:
                return "The jaws closed on nothing: release Space, then pinch again on the needle", "warn"
            if self.hand.guidance_on(self._hand_context):
                return "Move the jaws toward the green ghost (hold R to let the guidance lead)", "info"
            return "Move the jaws onto the needle (the guidance is off: G turns it on)", "info"
        return {ALIGN: ("Grasped: aligning the needle for the stitch", "info"),
                STITCH: ("Stitching: the needle runs along the stitch", "info"),
                SETTLE: ("Stitch done: settling", "info"),
                NO_GRASP: ("No grasp: the reach timed out", "fail")}.get(phase, ("Done", "info"))

    def update(self, t: float) -> None:
        """The page at this tick: poses every call (~30 Hz), the arrows, the numbers, the
        camera and the status every third (~10 Hz); only what changed is sent."""
        from pydrake.geometry import Rgba

        from drake_suture.kinematics.needle import grasp_transform
        from drake_suture.systems.supervisor import REACH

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
        self._pinch_check(t, check, reach)
        # within the tolerances (the check's own flag is set only while a close is requested)
        ready = bool(reach and np.all(np.isfinite(check[:3])) and np.all(check[:3] < self._tol))
        z_now = np.clip(check[4:6], [0, -np.pi / 2], [1, np.pi / 2]) if reach and np.all(np.isfinite(check[4:6])) else None
        if z_now is not None:
            self._pose("/teleop/current", X_WN @ grasp_transform(z_now, self.radius))
            self._visible("/teleop/current", True)
            self._colour("current", _READY if ready else _GHOST["current"])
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
        self._follow()
        status, level = self._status(t, phase, ready)
        behind = self.rate is not None and self.rate < 0.95
        detail = (("AWAY from the console | " if not self.hand.present(self._hand_context) else "")
                  + f"guidance {'on' if self.hand.guidance_on(self._hand_context) else 'off'}"
                  f" | {'fast' if self.hand.fast(self._hand_context) else 'slow'} | t = {t:.2f} s"
                  + (f" | {self.rate:.2f}x real time" if self.rate is not None else "")
                  + (": BEHIND REAL TIME" if behind else ""))
        self.publish({"kind": "running", "status": status, "level": level, "detail": detail, "phase": phase,
                      "ready": ready, "t": round(t, 6), "force_n": round(fn, 3), "force_limit_n": self._force_limit})


__all__ = ["PageView"]
