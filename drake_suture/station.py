"""Diagram factories: the arms on one discrete MultibodyPlant.

``MakeArmsDiagram`` is the foundation's diagram: the PSM (position controlled by
Drake's implicit joint PD on a SAP-family plant, with gravity feedforward) and
the MTM (torque actuated, held against gravity) at a 1 ms plant step.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder

from drake_suture.arms import add_mtm, add_psm
from drake_suture.scene import Scene
from drake_suture.systems.gravity import GravityCompensation

#: Pose of the MTM's DH frame 0 in the world: the surgeon's console, 1 m from the
#: patient side, joint 1 axis vertical, so the handle at home is in front of the base.
X_W_MTM = RigidTransform(RollPitchYaw(0.0, 0.0, np.pi / 2), [0.0, 1.0, 0.0])

#: Passive joint damping of the MTM hold in the arms demo [N·m·s/rad].
MTM_HOLD_DAMPING = 0.01


def plant_config(time_step: float = 0.001) -> MultibodyPlantConfig:
    """The plant configuration used throughout: discrete, SAP family (lagged)."""
    if not (np.isfinite(time_step) and time_step > 0):
        raise ValueError(f"time_step must be > 0 s; got {time_step}")
    return MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="lagged")


def MakeArmsDiagram(scene: Scene, time_step: float = 0.001, X_W_Mtm: RigidTransform = X_W_MTM) -> Diagram:
    """Builds PSM + MTM on one discrete plant.

    Exported ports:
      inputs  ``psm_desired_state`` (12: q_d, v_d), ``mtm_torque`` (7, added to the
              gravity hold);
      outputs ``psm_state`` (12), ``mtm_state`` (14), ``query_object``.
    Subsystems are named ``plant``, ``scene_graph``, ``psm_gravity``, ``mtm_hold``.
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(plant_config(time_step), builder)
    psm = add_psm(plant, scene.X_W_RCM)
    mtm = add_mtm(plant, X_W_Mtm)
    plant.Finalize()

    psm_gravity = builder.AddNamedSystem("psm_gravity", GravityCompensation(plant, psm))
    builder.Connect(plant.get_state_output_port(psm), psm_gravity.get_input_port())
    builder.Connect(psm_gravity.get_output_port(), plant.get_actuation_input_port(psm))

    mtm_hold = builder.AddNamedSystem("mtm_hold", GravityCompensation(plant, mtm, damping=MTM_HOLD_DAMPING))
    builder.Connect(plant.get_state_output_port(mtm), mtm_hold.get_input_port())
    mtm_sum = builder.AddNamedSystem("mtm_torque_sum", Adder(2, plant.num_actuated_dofs(mtm)))
    builder.Connect(mtm_hold.get_output_port(), mtm_sum.get_input_port(0))
    builder.Connect(mtm_sum.get_output_port(), plant.get_actuation_input_port(mtm))

    builder.ExportInput(plant.get_desired_state_input_port(psm), "psm_desired_state")
    builder.ExportInput(mtm_sum.get_input_port(1), "mtm_torque")
    builder.ExportOutput(plant.get_state_output_port(psm), "psm_state")
    builder.ExportOutput(plant.get_state_output_port(mtm), "mtm_state")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    diagram = builder.Build()
    diagram.set_name("arms")
    return diagram


def GetPlant(diagram: Diagram):
    """The MultibodyPlant inside a diagram built here."""
    return diagram.GetSubsystemByName("plant")


__all__ = ["MakeArmsDiagram", "GetPlant", "plant_config", "X_W_MTM"]
