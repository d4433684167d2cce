"""Random scenes: the needle's pose, the stitch and the PSM's placement drawn around a scene.

A :class:`SceneDistribution` perturbs a base :class:`~drake_suture.scenario.scene.Scene`; draw
``i`` of a set seeded ``S`` comes from ``numpy.random.default_rng([S, i, SCENE_STREAM])``, so it
depends on nothing else (a larger set extends a smaller one, and the draws of a study's operators,
from ``[S, i]``, are not shifted by it). Every range is ``[low, high]``, uniform, each axis drawn
alone; ``[0, 0]`` (``[1, 1]`` for the radius's scale) keeps that part of the base scene.

- the stitch: its three points shifted by ``stitch_position`` [m] per world axis, turned by
  ``stitch_yaw_deg`` about the vertical through its centre (the stitch plane's yaw), its radius
  scaled by ``stitch_radius_scale`` (the points scaled about the centre: the same arc, as a larger
  or smaller needle makes it);
- the needle before the grasp: the stitch's start pose moved by ``needle_position`` [m] (world)
  and turned by ``needle_rotation_deg`` (roll, pitch, yaw about the needle frame's own axes);
  ``[0, 0]`` for both leaves it at the stitch's start, as the paper's scene has it;
- the PSM's placement: the remote centre of motion moved by ``rcm_position`` [m] (world) and its
  roll-pitch-yaw by ``rcm_rotation_deg``.

Defaults, argued (the paper gives one scene): the stitch within ±1 cm and ±10° of the paper's (a
surgeon places a throw by eye on tissue, to about a centimetre and a few degrees of the plan);
radii within ±10 % of the scene's (99–121 mm around the paper's 110 mm needle); the needle
dropped within ±5 mm and ±10° of the stitch's start (where the previous throw left it, in the
field of view); the RCM within ±1 cm and ±3° (port placement and the setup joints' repeatability
between cases: the port is placed to ~1 cm on the body wall). A scene that leaves no grasp inside
the joint limits is a legal draw: a study counts it (its runs fail), it does not drop it.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

#: The third word of a scene draw's seed (``[seed, i, SCENE_STREAM]``).
SCENE_STREAM = 1
#: A range's largest magnitude per unit, a sanity bound (the scene's own bounds check the result).
_LIMITS = {"m": 0.1, "deg": 45.0}


@dataclass(frozen=True)
class SceneDistribution:
    """Perturbations of a scene (module docstring); every field ``[low, high]``, uniform."""

    stitch_position: tuple[float, float] = (-0.01, 0.01)
    stitch_yaw_deg: tuple[float, float] = (-10.0, 10.0)
    stitch_radius_scale: tuple[float, float] = (0.9, 1.1)
    needle_position: tuple[float, float] = (-0.005, 0.005)
    needle_rotation_deg: tuple[float, float] = (-10.0, 10.0)
    rcm_position: tuple[float, float] = (-0.01, 0.01)
    rcm_rotation_deg: tuple[float, float] = (-3.0, 3.0)

    #: Each field's unit (for its sanity bound and the docs).
    UNITS = {"stitch_position": "m", "stitch_yaw_deg": "deg", "stitch_radius_scale": "", "needle_position": "m",
             "needle_rotation_deg": "deg", "rcm_position": "m", "rcm_rotation_deg": "deg"}

    def validate(self, prefix: str = "distribution.") -> "SceneDistribution":
        """Raises ValueError naming the first field that is not ``[low, high]`` of finite numbers,
        low <= high, inside its sanity bound (±0.1 m, ±45°; a radius scale in [0.5, 2])."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"{prefix}{f.name} must be [low, high]; got {value!r}") from None
            if f.name == "stitch_radius_scale":
                bound_lo, bound_hi = 0.5, 2.0
            else:
                bound_hi = _LIMITS[self.UNITS[f.name]]
                bound_lo = -bound_hi
            if not (math.isfinite(lo) and math.isfinite(hi) and bound_lo <= lo <= hi <= bound_hi):
                raise ValueError(f"{prefix}{f.name} must be [low, high] with {bound_lo:g} <= low <= high <= "
                                 f"{bound_hi:g}{' ' + self.UNITS[f.name] if self.UNITS[f.name] else ''}; got {list(value)!r}")
        return self

    def draw(self, seed: int, index: int) -> dict:
        """Draw ``index`` of the set seeded ``seed``: the perturbation's numbers (plain floats)."""
        rng = np.random.default_rng([int(seed), int(index), SCENE_STREAM])

        def u(bounds, size=None):
            x = rng.uniform(float(bounds[0]), float(bounds[1]), size=size)
            return [float(v) for v in x] if size else float(x)

        return {"stitch_shift_m": u(self.stitch_position, 3), "stitch_yaw_deg": u(self.stitch_yaw_deg),
                "stitch_radius_scale": u(self.stitch_radius_scale), "needle_shift_m": u(self.needle_position, 3),
                "needle_rotation_deg": u(self.needle_rotation_deg, 3), "rcm_shift_m": u(self.rcm_position, 3),
                "rcm_rotation_deg": u(self.rcm_rotation_deg, 3)}

    def sample(self, scene, seed: int, index: int):
        """``scene`` with draw ``index`` of the set seeded ``seed`` applied (:func:`perturb`)."""
        return perturb(scene, self.draw(seed, index))


def perturb(scene, d: dict):
    """A copy of ``scene`` perturbed by the draw ``d`` of :meth:`SceneDistribution.draw`; validated
    (ValueError naming the field when a draw leaves the scene's bounds)."""
    from pydrake.common.schema import Rotation, Transform
    from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

    s = copy.deepcopy(scene)
    p_i, p_e, c = (np.asarray(v, dtype=float) for v in (s.stitch.p_i, s.stitch.p_e, s.stitch.c))
    scale = d["stitch_radius_scale"]
    yaw = math.radians(d["stitch_yaw_deg"])
    Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    shift = np.asarray(d["stitch_shift_m"], dtype=float)
    s.stitch.p_i, s.stitch.p_e = ((c + shift + scale * Rz @ (p - c)).tolist() for p in (p_i, p_e))
    s.stitch.c = (c + shift).tolist()
    s.needle_radius = None  # (the stitch's own |p_i − c|)
    start = RigidTransform(s.stitch_geometry().needle_pose(0.0)) if scene.needle_pose is None else \
        scene.needle_rest_pose()
    if any(d["needle_shift_m"]) or any(d["needle_rotation_deg"]):
        R = start.rotation() @ RotationMatrix(RollPitchYaw(np.deg2rad(d["needle_rotation_deg"])))
        X = RigidTransform(R, start.translation() + np.asarray(d["needle_shift_m"], dtype=float))
        pose = Transform()
        pose.translation = X.translation()
        pose.rotation = Rotation(X.rotation())
        s.needle_pose = pose
    s.rcm_position = (np.asarray(s.rcm_position, dtype=float) + np.asarray(d["rcm_shift_m"], dtype=float)).tolist()
    s.rcm_rpy_deg = (np.asarray(s.rcm_rpy_deg, dtype=float) + np.asarray(d["rcm_rotation_deg"], dtype=float)).tolist()
    return s.validate()


def feasible_fraction(scene, num_samples: int, lam: float, limits=None, points: int = 21) -> float:
    """The fraction of a ``points × points`` grid of the grasp manifold whose stitch stays inside
    the joint limits (``H(z)`` finite, :func:`drake_suture.kinematics.grasp.grid_search`); 0 when
    the scene leaves no feasible grasp."""
    from drake_suture.kinematics import grasp

    kwargs = {} if limits is None else {"limits": limits}
    H = grasp.grid_search(scene, points, points, num_samples=num_samples, lam=lam, **kwargs)[4]
    return float(np.isfinite(H).mean())


__all__ = ["SCENE_STREAM", "SceneDistribution", "feasible_fraction", "perturb"]
