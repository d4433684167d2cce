"""Writes ``models/psm.sdf`` and ``models/mtm.sdf`` from the DH tables.

The SDFormat files are committed; ``python models/writer.py models/``
regenerates them, and a test checks the committed files are what this writes, so
the MultibodyPlant models and the NumPy kinematics share one DH table.

The dynamics (masses, inertias, reflected rotor inertias, damping, effort limits,
PD gains) are stated once here and read back from the plant by every model-based
controller. Where they come from:

- Effort limits, both arms: the dVRK's maximum joint efforts, :data:`DVRK_EFFORT_LIMITS`
  (one table; sawIntuitiveResearchKit's arm configuration, ``share/kinematic/PSM.json``
  with the large needle driver's ``tool/LARGE_NEEDLE_DRIVER_400006.json`` and
  ``share/kinematic/MTMR.json``: the per-joint maximum effort ``ftmax`` the dVRK
  software allows, the sawRobotIO1394 current limit over the torque constant; the
  figures as read from that configuration).
- MTM distal link masses (links 4–7) and the MTM's viscous joint damping: identified
  on a real MTM by the dVRK dynamics identification package (Wang, Gondokaryono,
  Munawar, Fischer, "A convex optimization-based dynamic model identification
  package for the da Vinci Research Kit", RA-L 2019; WPI-AIM/dvrk_dynamics_identification,
  ``data/mtm/dynamic_params/params.json``: ``m`` and ``Fv`` of its links 6–9 for
  joints 4–7, of links 1, 2 and 4 for joints 1–3), rounded; see :data:`MTM_MASSES`
  and :data:`MTM_DAMPING`.
- Everything else (the PSM's and the proximal MTM links' masses and inertias, the
  link inertias from rod/box shapes, rotor inertias, the PSM's damping and PD gains)
  is a plausible value of the right order, not a published one: the identified
  parameter sets lump the parallelograms, counterweights and springs, which these
  serial models do not have (DVRK_KINEMATICS.md).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix

from drake_suture.kinematics import mtm, psm
from drake_suture.kinematics.psm import DVRK_EFFORT_LIMITS, GRIPPER_DEPTH, R_TE
from drake_suture.kinematics.spatial import rot_x, rot_z

@dataclass
class Body:
    """Mass properties and visuals of one link, in the link frame."""

    mass: float
    com: tuple[float, float, float]
    # Principal moments about the COM along the link axes.
    inertia: tuple[float, float, float]
    visuals: list[str] = field(default_factory=list)


@dataclass
class JointSpec:
    name: str
    kind: str  # "revolute" | "prismatic"
    lower: float
    upper: float
    effort: float
    velocity: float
    damping: float
    rotor_inertia: float
    gear_ratio: float
    pd: tuple[float, float] | None = None  # (p, d) gains for Drake's implicit PD


def _pose_text(R: np.ndarray, p) -> str:
    rpy = RollPitchYaw(RotationMatrix(R)).vector()
    vals = list(np.asarray(p, dtype=float)) + list(rpy)
    return " ".join(_num(v) for v in vals)


def _num(v: float) -> str:
    v = 0.0 if abs(v) < 1e-15 else float(v)
    return f"{v:.15g}"


def _rod_inertia(mass: float, length: float, radius: float) -> tuple[float, float]:
    """(transverse, axial) inertia of a solid cylinder about its COM."""
    return mass * (3 * radius**2 + length**2) / 12.0, mass * radius**2 / 2.0


def _box_inertia(mass: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    return (mass * (sy**2 + sz**2) / 12.0, mass * (sx**2 + sz**2) / 12.0, mass * (sx**2 + sy**2) / 12.0)


def _cylinder_visual(name: str, start, end, radius: float, rgba: str) -> str:
    """A cylinder visual between two points of the link frame."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    axis = end - start
    length = float(np.linalg.norm(axis))
    z = axis / length
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return (
        f'      <visual name="{name}"><pose>{_pose_text(R, (start + end) / 2)}</pose>'
        f"<geometry><cylinder><radius>{_num(radius)}</radius><length>{_num(length)}</length></cylinder></geometry>"
        f"<material><diffuse>{rgba}</diffuse></material></visual>"
    )


def _box_visual(name: str, center, size, rgba: str, R=None) -> str:
    """A box visual at ``center`` of the link frame, its edges along the link axes (or along ``R``'s columns)."""
    pose = _pose_text(np.eye(3) if R is None else np.asarray(R, float), center)
    return (
        f'      <visual name="{name}"><pose>{pose}</pose>'
        f"<geometry><box><size>{' '.join(_num(s) for s in size)}</size></box></geometry>"
        f"<material><diffuse>{rgba}</diffuse></material></visual>"
    )


def _link_text(name: str, parent: str | None, X_parent_link: np.ndarray, body: Body) -> str:
    pose = ""
    if parent is not None:
        pose = f'    <pose relative_to="{parent}">{_pose_text(X_parent_link[:3, :3], X_parent_link[:3, 3])}</pose>\n'
    ixx, iyy, izz = (max(v, 1e-9) for v in body.inertia)
    lines = [
        f'  <link name="{name}">',
        pose.rstrip("\n") if pose else None,
        "    <inertial>",
        f"      <pose>{' '.join(_num(c) for c in body.com)} 0 0 0</pose>",
        f"      <mass>{_num(body.mass)}</mass>",
        f"      <inertia><ixx>{_num(ixx)}</ixx><iyy>{_num(iyy)}</iyy><izz>{_num(izz)}</izz>"
        "<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>",
        "    </inertial>",
        *body.visuals,
        "  </link>",
    ]
    return "\n".join(line for line in lines if line is not None)


def _joint_text(spec: JointSpec, parent: str, child: str) -> str:
    gains = f'\n    <drake:controller_gains p="{_num(spec.pd[0])}" d="{_num(spec.pd[1])}"/>' if spec.pd else ""
    return (
        f'  <joint name="{spec.name}" type="{spec.kind}">\n'
        f"    <parent>{parent}</parent>\n    <child>{child}</child>\n"
        "    <axis>\n      <xyz>0 0 1</xyz>\n"
        f"      <limit><lower>{_num(spec.lower)}</lower><upper>{_num(spec.upper)}</upper>"
        f"<effort>{_num(spec.effort)}</effort><velocity>{_num(spec.velocity)}</velocity></limit>\n"
        f"      <dynamics><damping>{_num(spec.damping)}</damping></dynamics>\n    </axis>\n"
        f"    <drake:rotor_inertia>{_num(spec.rotor_inertia)}</drake:rotor_inertia>\n"
        f"    <drake:gear_ratio>{_num(spec.gear_ratio)}</drake:gear_ratio>{gains}\n"
        "  </joint>"
    )


def _frame_text(name: str, attached_to: str, R: np.ndarray, p) -> str:
    return f'  <frame name="{name}" attached_to="{attached_to}"><pose relative_to="{attached_to}">{_pose_text(R, p)}</pose></frame>'


def _homogeneous(R, p) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = p
    return X


def _model(name: str, comment: str, parts: list[str]) -> str:
    body = "\n".join(parts)
    return (
        '<?xml version="1.0"?>\n'
        f"<!-- {comment}\n     Generated by drake_suture.models.writer; edit that module, not this file. -->\n"
        '<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n'
        f'<model name="{name}">\n{body}\n</model>\n</sdf>\n'
    )


# --- PSM ------------------------------------------------------------------------------

GREY, DARK, METAL, GOLD = "0.6 0.6 0.65 1", "0.2 0.2 0.25 1", "0.75 0.75 0.8 1", "0.85 0.7 0.2 1"
#: The instrument's colours: a black shaft (as the da Vinci's instruments have), a grey wrist, silver jaws.
SHAFT, WRIST, JAWS = "0.07 0.07 0.08 1", "0.45 0.46 0.5 1", "0.85 0.86 0.9 1"

#: Reflected rotor inertias of the PSM (plausible values) and its PD gains (``psm.PD_GAINS``).
PSM_JOINTS = [
    JointSpec("outer_yaw", "revolute", 0, 0, effort=0, velocity=psm.VELOCITY_LIMITS[0], damping=0.05,
              rotor_inertia=5e-6, gear_ratio=60.0, pd=psm.PD_GAINS[0]),
    JointSpec("outer_pitch", "revolute", 0, 0, effort=0, velocity=psm.VELOCITY_LIMITS[1], damping=0.05,
              rotor_inertia=5e-6, gear_ratio=60.0, pd=psm.PD_GAINS[1]),
    JointSpec("outer_insertion", "prismatic", 0, 0, effort=0, velocity=psm.VELOCITY_LIMITS[2], damping=0.5,
              rotor_inertia=1e-6, gear_ratio=500.0, pd=psm.PD_GAINS[2]),
    JointSpec("outer_roll", "revolute", 0, 0, effort=0, velocity=psm.VELOCITY_LIMITS[3], damping=1e-4,
              rotor_inertia=1e-6, gear_ratio=30.0, pd=psm.PD_GAINS[3]),
    JointSpec("wrist_pitch", "revolute", 0, 0, effort=0, velocity=psm.VELOCITY_LIMITS[4], damping=1e-4,
              rotor_inertia=1e-6, gear_ratio=30.0, pd=psm.PD_GAINS[4]),
    JointSpec("wrist_yaw", "revolute", 0, 0, effort=0, velocity=psm.VELOCITY_LIMITS[5], damping=1e-4,
              rotor_inertia=1e-6, gear_ratio=30.0, pd=psm.PD_GAINS[5]),
]
for _spec, _effort in zip(PSM_JOINTS, DVRK_EFFORT_LIMITS["psm"]):
    _spec.effort = float(_effort)
for _spec, _lo, _hi in zip(PSM_JOINTS, psm.LOWER_LIMITS, psm.UPPER_LIMITS):
    _spec.lower, _spec.upper = float(_lo), float(_hi)

#: The shaft's radius [m] (an 8 mm instrument) and the wrist's.
SHAFT_RADIUS, WRIST_RADIUS = 0.0042, 0.0028


def _shaft_visuals(shaft_len: float) -> list[str]:
    """The instrument's shaft in frame 4 (its axis z_4, the wrist at the origin): a black tube
    ending in a grey collar where the wrist's clevis is held."""
    return [_cylinder_visual("shaft", (0, 0, -shaft_len), (0, 0, -0.006), SHAFT_RADIUS, SHAFT),
            _cylinder_visual("shaft_collar", (0, 0, -0.006), (0, 0, -0.0025), SHAFT_RADIUS, WRIST)]


def _wrist_visuals() -> list[str]:
    """The wrist in frame 5: the pitch pin (along z_5), the clevis from the pitch to the yaw
    axis (9.1 mm along x_5), and the yaw pin the jaws turn on (along the yaw axis)."""
    a = psm.DH_A[5]
    return [_cylinder_visual("pitch_pin", (0, 0, -0.0032), (0, 0, 0.0032), 0.0012, WRIST),
            _cylinder_visual("clevis", (0, 0, 0), (a, 0, 0), WRIST_RADIUS, WRIST),
            _cylinder_visual("yaw_pin", (a, -0.0026, 0), (a, 0.0026, 0), 0.0010, WRIST)]


def _jaw_visuals() -> list[str]:
    """The two jaws in frame 6: plates from the pivot along the jaw direction z_T = y_6, either
    side of the needle's gap along y_T = -x_6 (:data:`psm.JAW_GAP`), each with a narrower tip."""
    L, w, th, gap = psm.JAW_LENGTH, psm.JAW_WIDTH, psm.JAW_THICKNESS, psm.JAW_GAP
    visuals = []
    for side, name in ((+1, "upper"), (-1, "lower")):
        x = side * (gap + th) / 2
        visuals.append(_box_visual(f"jaw_{name}", (x, 0.35 * L, 0), (th, 0.7 * L, w), JAWS))
        visuals.append(_box_visual(f"jaw_{name}_tip", (x, 0.85 * L, 0), (th, 0.3 * L, 0.6 * w), JAWS))
    return visuals


def _psm_bodies() -> list[Body]:
    shaft_len = psm.DH_D[3]
    t1 = _box_inertia(1.0, 0.30, 0.05, 0.05)
    t2 = _box_inertia(0.8, 0.04, 0.35, 0.04)
    t3 = _box_inertia(0.4, 0.06, 0.06, 0.08)
    rod_t, rod_a = _rod_inertia(0.08, shaft_len, 0.0042)
    return [
        # 1 outer yaw: the arm's yaw link behind the RCM (the shaft points along -x_1 at q2 = 0).
        # Counterbalanced (COM_BALANCED): its mass centre on the RCM, on the yaw and pitch axes.
        Body(1.0, (0, 0, 0), t1, [_box_visual("yaw_link", (0.20, 0, 0), (0.30, 0.05, 0.05), GREY)]),
        # 2 outer pitch: the parallelogram, behind the RCM along +y_2 (the shaft is along -y_2).
        Body(0.8, (0, 0, 0), t2, [_box_visual("pitch_link", (0, 0.25, 0), (0.04, 0.35, 0.04), GREY)]),
        # 3 insertion carriage carrying the tool housing, at the back end of the shaft.
        Body(0.4, (0, 0, 0), t3, [_box_visual("tool_housing", (0, 0, -0.02), (0.06, 0.06, 0.08), DARK)]),
        # 4 outer roll: the tool shaft, from the housing to the wrist (frame 4 is at the wrist).
        Body(0.08, (0, 0, -shaft_len / 2), (rod_t, rod_t, rod_a), _shaft_visuals(shaft_len)),
        # 5 wrist pitch: the clevis between the pitch and the yaw axes (9.1 mm along x_5).
        Body(0.005, (psm.DH_A[5] / 2, 0, 0), _box_inertia(0.005, 0.0091, 0.006, 0.006), _wrist_visuals()),
        # 6 wrist yaw: the jaws, 10.2 mm along y_6 (= z of the tool-tip frame).
        Body(0.003, (0, psm.JAW_LENGTH / 2, 0), _box_inertia(0.003, 0.003, psm.JAW_LENGTH, 0.002), _jaw_visuals()),
    ]


def _psm_link_pose(i: int) -> np.ndarray:
    """Zero-configuration pose of DH frame i+1 in frame i (modified DH)."""
    theta = 0.0 if psm.PRISMATIC[i] else psm.DH_OFFSET[i]
    d = psm.DH_OFFSET[i] if psm.PRISMATIC[i] else psm.DH_D[i]
    R = rot_x(psm.DH_ALPHA[i]) @ rot_z(theta)
    return _homogeneous(R, np.array([psm.DH_A[i], 0, 0]) + R[:, 2] * d)


def psm_sdf() -> str:
    """SDFormat text of the PSM (large needle driver) from the modified DH table."""
    parts = [_link_text("psm_base", None, np.eye(4),
                        Body(2.0, (0, 0, 0.3), _box_inertia(2.0, 0.1, 0.1, 0.2),
                             [_box_visual("base", (0, 0, 0.35), (0.08, 0.08, 0.15), DARK)]))]
    names = ["psm_base"] + [f"psm_link{i + 1}" for i in range(6)]
    for i, (spec, body) in enumerate(zip(PSM_JOINTS, _psm_bodies())):
        parts.append(_link_text(names[i + 1], names[i], _psm_link_pose(i), body))
        parts.append(_joint_text(spec, names[i], names[i + 1]))
    parts += [
        _frame_text("rcm", "psm_base", np.eye(3), (0, 0, 0)),
        _frame_text("tool_tip", "psm_link6", psm.R_6T, (0, 0, 0)),
        _frame_text("gripper", "tool_tip", R_TE, (0, 0, GRIPPER_DEPTH)),
        _frame_text("jaw_tip", "tool_tip", np.eye(3), (0, 0, psm.JAW_LENGTH)),
    ]
    return _model(
        "psm",
        "dVRK PSM with the large needle driver (modified DH, DVRK_KINEMATICS.md), joint limits of the\n"
        "     paper's Table II. psm_base/rcm is DH frame 0 (the RCM); psm_link<i> is DH frame i; tool_tip\n"
        "     is the dVRK control point; gripper is the paper's F_e (mid-jaw); jaw_tip is 10.2 mm out.",
        parts,
    )


# --- MTM ------------------------------------------------------------------------------

#: MTM link masses [kg] (yaw base, upper arm, forearm, wrist platform, wrist pitch,
#: wrist yaw, roll/handle). Links 4–7 are the identified masses (params.json links
#: 6–9: 0.2078, 0.0660, 0.0500, 0.0200 kg); links 1–3 are plausible values (the
#: identified set lumps the parallelogram and counterweight, which are not modelled
#: here: the controller compensates the gravity it reads from the plant).
MTM_MASSES = (0.8, 0.6, 0.4, 0.208, 0.066, 0.050, 0.020)

#: MTM viscous joint damping B of eq. (19) [N·m·s/rad], identified (params.json ``Fv``
#: of links 1, 2, 4, 6, 7, 8, 9: 0.0491, 0.0925, 0.0619, 0.0048, 0.0007, 0.0023, 0.0001).
MTM_DAMPING = (0.049, 0.093, 0.06, 0.0048, 0.0007, 0.0023, 0.0001)

#: MTM motor gearing (plausible): reflected rotor inertia ``rotor · gear²`` of
#: 2.5e-3 kg·m² on joints 1–3 and 4e-4 kg·m² on the wrist (small capstan-driven motors).
MTM_JOINTS = [
    JointSpec(name, "revolute", float(lo), float(hi), effort=float(effort), velocity=float(vel), damping=damping,
              rotor_inertia=1e-6, gear_ratio=gear)
    for name, lo, hi, vel, effort, damping, gear in zip(
        mtm.JOINT_NAMES, mtm.LOWER_LIMITS, mtm.UPPER_LIMITS, mtm.VELOCITY_LIMITS,
        DVRK_EFFORT_LIMITS["mtm"], MTM_DAMPING, (50.0, 50.0, 50.0, 20.0, 20.0, 20.0, 20.0))
]


#: 0-based MTM links whose mass centre sits on their joint axis (the counterweight, COM_BALANCED).
MTM_BALANCED_LINKS = (1, 2)


def _mtm_body(i: int) -> Body:
    """Link i (0-based) of the MTM, in its joint frame L_i (z = joint axis)."""
    mass = MTM_MASSES[i]
    a, d = mtm.DH_A[i], mtm.DH_D[i]
    end = np.array([a, 0.0, d])
    length = float(np.linalg.norm(end))
    colour = GREY if i < 3 else GOLD
    if length > 1e-9:
        t, ax = _rod_inertia(mass, length, 0.015)
        # Rod principal moments expressed along the link axes (the rod lies along x or z).
        inertia = (ax, t, t) if a > 0 else (t, t, ax)
        visuals = [_cylinder_visual(f"link{i + 1}", (0, 0, 0), end, 0.015, colour)]
        # Upper arm and forearm counterbalanced (COM_BALANCED): mass centre on their joint axis.
        com = (0.0, 0.0, 0.0) if i in MTM_BALANCED_LINKS else tuple(end / 2)
        return Body(mass, com, inertia, visuals)
    size = 0.06 if i == 0 else 0.03
    return Body(mass, (0, 0, 0), _box_inertia(mass, size, size, size),
                [_box_visual(f"link{i + 1}", (0, 0, 0), (size, size, size), colour)])


def _mtm_link_pose(i: int) -> np.ndarray:
    """Zero-configuration pose of joint frame L_{i+1} in L_i (L_0 the base)."""
    if i == 0:
        return _homogeneous(rot_z(mtm.DH_OFFSET[0]), (0, 0, 0))
    k = i - 1
    R = rot_x(mtm.DH_ALPHA[k])
    X_dh = _homogeneous(R, (mtm.DH_A[k], 0, mtm.DH_D[k]))  # TransZ(d) TransX(a) RotX(alpha)
    return X_dh @ _homogeneous(rot_z(mtm.DH_OFFSET[i]), (0, 0, 0))


def mtm_sdf() -> str:
    """SDFormat text of the MTMR from its standard DH table (torque actuated, no PD)."""
    parts = [_link_text("mtm_base", None, np.eye(4),
                        Body(5.0, (0, 0, -0.1), _box_inertia(5.0, 0.15, 0.15, 0.2),
                             [_box_visual("base", (0, 0, -0.12), (0.12, 0.12, 0.2), DARK)]))]
    names = ["mtm_base"] + [f"mtm_link{i + 1}" for i in range(7)]
    for i, spec in enumerate(MTM_JOINTS):
        parts.append(_link_text(names[i + 1], names[i], _mtm_link_pose(i), _mtm_body(i)))
        parts.append(_joint_text(spec, names[i], names[i + 1]))
    # DH frame 7 = L_7 (d_7 = a_7 = alpha_7 = 0): the operator's hand acts at the handle.
    parts.append(_frame_text("handle", "mtm_link7", np.eye(3), (0, 0, 0)))
    return _model(
        "mtm",
        "dVRK MTMR as a serial 7-joint arm (standard DH, DVRK_KINEMATICS.md; the parallelogram and\n"
        "     counterweights are not modelled). mtm_base is DH frame 0; mtm_link<i> turns about z_{i-1}\n"
        "     and its frame is DH frame i-1 rotated by theta_i; handle is DH frame 7.",
        parts,
    )


MODEL_FILES = {"psm.sdf": psm_sdf, "mtm.sdf": mtm_sdf}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", type=Path, help="folder to write the .sdf files into (models/ in the repository)")
    args = parser.parse_args(argv)
    if not args.out_dir.is_dir():
        parser.error(f"out_dir {str(args.out_dir)!r} is not a folder")
    for name, make in MODEL_FILES.items():
        (args.out_dir / name).write_text(make())
        print(f"wrote {args.out_dir / name}")


if __name__ == "__main__":
    main()
