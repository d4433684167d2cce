"""Adding the PSM and MTM models to a MultibodyPlant.

Models are referenced as ``package://drake_suture/<file>``; the package is the
repository's top-level ``models/`` folder (``package.xml``, the SDFormat files and their
generator), installed inside the wheel as ``drake_suture.models``, so editable and
non-editable installs both find it.
"""

from __future__ import annotations

from pathlib import Path

from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

PACKAGE_NAME = "drake_suture"
PSM_URL = f"package://{PACKAGE_NAME}/psm.sdf"
MTM_URL = f"package://{PACKAGE_NAME}/mtm.sdf"


def models_dir() -> Path:
    """Folder holding ``package.xml`` and the model files: the installed ``drake_suture.models``,
    or, for the package's source tree imported in place (``python -m drake_suture.cli`` in the
    repository's root, which puts the source ahead of the installed copy), the repository's
    top-level ``models/``."""
    from importlib import resources

    try:
        here = Path(str(resources.files("drake_suture.models")))
    except ModuleNotFoundError:
        here = Path(__file__).resolve().parents[2] / "models"
    if (here / "package.xml").exists():
        return here
    raise FileNotFoundError(
        "drake_suture's models (package.xml, psm.sdf, mtm.sdf) were not found: "
        "reinstall the package (pip install .)"
    )


def make_parser(plant: MultibodyPlant) -> Parser:
    """A Parser that resolves ``package://drake_suture/...``."""
    parser = Parser(plant)
    if not parser.package_map().Contains(PACKAGE_NAME):
        parser.package_map().Add(PACKAGE_NAME, str(models_dir()))
    return parser


def _add_welded(plant: MultibodyPlant, url: str, base: str, X_WB: RigidTransform, name: str) -> ModelInstanceIndex:
    if not isinstance(X_WB, RigidTransform):
        raise ValueError(f"the pose of {name} must be a pydrake RigidTransform; got {type(X_WB).__name__}")
    (instance,) = make_parser(plant).AddModels(url=url)
    plant.RenameModelInstance(instance, name)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(base, instance), X_WB)
    return instance


def add_psm(plant: MultibodyPlant, X_W_RCM: RigidTransform, name: str = "psm",
            limits=None) -> ModelInstanceIndex:
    """Adds the PSM with its RCM frame (DH frame 0) welded at ``X_W_RCM``.

    The PSM's actuators carry PD gains (``<drake:controller_gains>``): on a discrete
    SAP-family plant they are Drake's implicit joint PD, driven by
    ``plant.get_desired_state_input_port(instance)``.

    ``limits`` (a :class:`drake_suture.kinematics.psm.JointLimits`): the joints' position limits
    are set to it (``Joint.set_position_limits``, before ``Finalize``); ``None`` keeps
    the model file's, Table II (``psm.PAPER``). One model file serves every set.
    """
    instance = _add_welded(plant, PSM_URL, "psm_base", X_W_RCM, name)
    if limits is not None:
        set_psm_position_limits(plant, instance, limits)
    return instance


def set_psm_position_limits(plant: MultibodyPlant, instance: ModelInstanceIndex, limits) -> None:
    """Sets the PSM joints' position limits to ``limits`` (a ``psm.JointLimits``; before ``Finalize``)."""
    from drake_suture.kinematics import psm

    if not isinstance(limits, psm.JointLimits):
        raise ValueError(f"limits must be a drake_suture.kinematics.psm.JointLimits; got {type(limits).__name__}")
    if plant.is_finalized():
        raise ValueError("the PSM's joint limits must be set before plant.Finalize()")
    for i, joint_name in enumerate(psm.JOINT_NAMES):
        plant.GetJointByName(joint_name, instance).set_position_limits([limits.lower[i]], [limits.upper[i]])


def add_mtm(plant: MultibodyPlant, X_W_Base: RigidTransform, name: str = "mtm") -> ModelInstanceIndex:
    """Adds the MTMR with its DH frame 0 welded at ``X_W_Base`` (torque actuated)."""
    return _add_welded(plant, MTM_URL, "mtm_base", X_W_Base, name)
