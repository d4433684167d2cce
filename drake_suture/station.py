"""The dVRK station: the simulated hardware, behind CRTK-named ports.

``MakeDvrkStation(scenario)`` builds what stands in for the robot — one discrete
MultibodyPlant (SAP, ``lagged``) holding the PSM, the MTM and the needle — and
exports the hardware interface under the names of the dVRK's CRTK clients
(``measured_js``, ``servo_jp``, ``servo_jf``, ``measured_cp``), as Drake's
``MakeHardwareStation`` exports its drivers' ports. The task systems
(:func:`drake_suture.diagram.MakeSutureDiagram`) sit on top; a real arm could stand
behind the same ports.

Inside: the PSM is position controlled by the plant's implicit joint PD (the gains
in ``drake_suture/models/psm.sdf``) with gravity feedforward from Drake's C++ ``InverseDynamics``
in gravity-compensation mode on a PSM-only control plant (the needle's weight, a few
grams, is not in it: the dVRK's controller does not know it either); the MTM is
torque actuated; the operator's hand acts on the MTM handle as an externally applied
spatial force.

Ports (``[v; ω]`` / ``[f; τ]`` order where 6-vectors are spatial, world frame):

=====================  ======  ====================================================
``psm.servo_jp``       in 12   PSM joint command ``[q_d; q̇_d]`` (positions with
                               velocity feedforward) for the joint PD
``mtm.servo_jf``       in 7    MTM joint efforts [N·m] (the controller's, gravity
                               compensation included)
``mtm.handle_wrench``  in 6    the operator's wrench on the handle ``[f; τ]``
                               (world, at the handle frame's origin)
``psm.measured_js``    out 12  PSM ``[q; v]``
``psm.measured_jf``    out 6   PSM joint efforts applied (PD + feedforward, after
                               the effort limits)
``psm.measured_cp``    out     RigidTransform: the gripper frame F_e in the world
``psm.measured_cv``    out 6   the gripper frame's twist ``[v; ω]`` (world)
``psm.feedforward_jf`` out 6   the gravity feedforward added to the PD [N·m, N]
``mtm.measured_js``    out 14  MTM ``[q; v]``
``mtm.measured_jf``    out 7   MTM joint efforts applied (after the effort limits)
``mtm.measured_cp``    out     RigidTransform: the handle frame in the world
``mtm.measured_cv``    out 6   the handle's twist ``[v; ω]`` (world)
``needle.measured_cp`` out     RigidTransform: the needle's true pose (frame N)
``body_poses``         out     the plant's body poses (for trackers and probes)
``query_object``       out     SceneGraph's query object
=====================  ======  ====================================================

Subsystems: ``plant``, ``scene_graph``, ``psm_gravity``, ``handle_wrench``, the three
``*_pose`` selectors, ``psm_gripper_velocity``, ``mtm_handle_velocity``, and ``meshcat_visualizer`` when a Meshcat is given.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import (AddMultibodyPlant, ExternallyAppliedSpatialForce, MultibodyPlant,
                                     MultibodyPlantConfig)
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem

from drake_suture.models.arms import add_mtm, add_psm
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.models.needle import add_needle
from drake_suture.systems.gravity import instance_actuation_selector

#: The station's CRTK port names.
PSM_SERVO_JP, PSM_MEASURED_JS, PSM_MEASURED_JF, PSM_MEASURED_CP, PSM_MEASURED_CV, PSM_FEEDFORWARD_JF = (
    "psm.servo_jp", "psm.measured_js", "psm.measured_jf", "psm.measured_cp", "psm.measured_cv", "psm.feedforward_jf")
MTM_SERVO_JF, MTM_MEASURED_JS, MTM_MEASURED_JF, MTM_MEASURED_CP, MTM_MEASURED_CV, MTM_HANDLE_WRENCH = (
    "mtm.servo_jf", "mtm.measured_js", "mtm.measured_jf", "mtm.measured_cp", "mtm.measured_cv", "mtm.handle_wrench")
NEEDLE_MEASURED_CP = "needle.measured_cp"


def plant_config(time_step: float = 0.001) -> MultibodyPlantConfig:
    """The plant configuration used throughout: discrete, SAP family (lagged)."""
    if not (np.isfinite(time_step) and time_step > 0):
        raise ValueError(f"time_step must be > 0 s; got {time_step}")
    return MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="lagged")


class FramePose(LeafSystem):
    """Outputs ``pose`` (RigidTransform): a frame's pose in the world, from the plant's body poses."""

    def __init__(self, frame):
        super().__init__()
        self._body = int(frame.body().index())
        self._X_BF = frame.GetFixedPoseInBodyFrame()
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort("pose", lambda: AbstractValue.Make(RigidTransform()), self._calc,
                                       prerequisites_of_calc={self._poses.ticket()})

    def _calc(self, context, output):
        output.set_value(self._poses.Eval(context)[self._body] @ self._X_BF)


class FrameVelocity(LeafSystem):
    """Outputs ``velocity`` (6, ``[v; ω]`` world): the spatial velocity of a frame's origin,
    from the plant's body poses and spatial velocities (``v_F = v_B + ω × R_WB p_BF``)."""

    def __init__(self, frame):
        super().__init__()
        self._body = int(frame.body().index())
        self._p_BF = frame.GetFixedPoseInBodyFrame().translation().copy()
        self._p_BF_floats = tuple(self._p_BF.tolist())
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        from pydrake.multibody.math import SpatialVelocity

        self._velocities = self.DeclareAbstractInputPort("body_spatial_velocities",
                                                         AbstractValue.Make([SpatialVelocity()]))
        self.DeclareVectorOutputPort("velocity", 6, self._calc,
                                     prerequisites_of_calc={self._poses.ticket(), self._velocities.ticket()})

    def _calc(self, context, output):
        R = self._poses.Eval(context)[self._body].rotation().matrix()
        V = self._velocities.Eval(context)[self._body].get_coeffs()  # [ω; v] (Drake's order)
        px, py, pz = self._p_BF_floats
        rx = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz
        ry = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz
        rz = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz
        wx, wy, wz, vx, vy, vz = V.tolist()
        output.SetFromVector([vx + wy * rz - wz * ry, vy + wz * rx - wx * rz, vz + wx * ry - wy * rx, wx, wy, wz])


class HandleWrench(LeafSystem):
    """The operator's wrench ``[f; τ]`` (world, at the handle origin) as the plant's applied spatial force.

    A non-finite wrench raises ValueError (the run is aborted and says so): a garbage
    input is not silently dropped.
    """

    def __init__(self, handle_frame):
        super().__init__()
        self._force = ExternallyAppliedSpatialForce()
        self._force.body_index = handle_frame.body().index()
        self._force.p_BoBq_B = handle_frame.GetFixedPoseInBodyFrame().translation()
        self._wrench = self.DeclareVectorInputPort("wrench", 6)
        self.DeclareAbstractOutputPort("spatial_forces",
                                       lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc,
                                       prerequisites_of_calc={self._wrench.ticket()})

    def _calc(self, context, output):
        w = self._wrench.Eval(context)
        if not np.all(np.isfinite(w)):
            raise ValueError(f"mtm.handle_wrench is not finite: {np.asarray(w).tolist()}")
        self._force.F_Bq_W = SpatialForce(w[3:], w[:3])
        output.set_value([self._force])  # (copied into the output value)


def MakeDvrkStation(scenario, meshcat=None) -> Diagram:
    """The simulated dVRK (PSM, MTM, needle) with CRTK-named ports (see the module docstring).

    Args:
      scenario: a :class:`~drake_suture.scenario.SutureScenario` (its scene places the
        PSM and the needle; ``plant_time_step`` sets the plant's step).
      meshcat: an optional Meshcat; a ``MeshcatVisualizer`` is added for it.
    """
    from drake_suture.scenario import needle_rest_pose

    scene = scenario.resolved_scene()
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(plant_config(scenario.plant_time_step), builder)
    psm = add_psm(plant, scene.X_W_RCM, limits=scenario.joint_limits())
    mtm = add_mtm(plant, X_W_MTM)
    add_needle(plant, psm, scene.radius, needle_rest_pose(scene))
    plant.Finalize()

    # PSM gravity feedforward in C++ on a PSM-only control plant (the same model file).
    control_plant = MultibodyPlant(0.0)
    add_psm(control_plant, scene.X_W_RCM, limits=scenario.joint_limits())
    control_plant.Finalize()
    if not np.array_equal(instance_actuation_selector(plant, psm), np.eye(plant.num_velocities(psm))):
        raise ValueError("the PSM model's actuators must follow its joint order")  # (true of drake_suture/models/psm.sdf)
    gravity = builder.AddNamedSystem("psm_gravity", InverseDynamics(
        control_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    builder.Connect(plant.get_state_output_port(psm), gravity.get_input_port_estimated_state())
    builder.Connect(gravity.get_output_port_generalized_force(), plant.get_actuation_input_port(psm))

    wrench = builder.AddNamedSystem("handle_wrench", HandleWrench(plant.GetFrameByName("handle", mtm)))
    builder.Connect(wrench.get_output_port(), plant.get_applied_spatial_force_input_port())
    poses = {}
    for name, frame in (("psm_gripper_pose", plant.GetFrameByName("gripper", psm)),
                        ("mtm_handle_pose", plant.GetFrameByName("handle", mtm)),
                        ("needle_pose", plant.GetBodyByName("needle").body_frame())):
        poses[name] = builder.AddNamedSystem(name, FramePose(frame))
        builder.Connect(plant.get_body_poses_output_port(), poses[name].get_input_port())

    builder.ExportInput(plant.get_desired_state_input_port(psm), PSM_SERVO_JP)
    builder.ExportInput(plant.get_actuation_input_port(mtm), MTM_SERVO_JF)
    builder.ExportInput(wrench.get_input_port(), MTM_HANDLE_WRENCH)
    builder.ExportOutput(plant.get_state_output_port(psm), PSM_MEASURED_JS)
    builder.ExportOutput(plant.get_net_actuation_output_port(psm), PSM_MEASURED_JF)
    gripper_velocity = builder.AddNamedSystem("psm_gripper_velocity", FrameVelocity(plant.GetFrameByName("gripper", psm)))
    builder.Connect(plant.get_body_poses_output_port(), gripper_velocity.GetInputPort("body_poses"))
    builder.Connect(plant.get_body_spatial_velocities_output_port(),
                    gripper_velocity.GetInputPort("body_spatial_velocities"))
    builder.ExportOutput(poses["psm_gripper_pose"].get_output_port(), PSM_MEASURED_CP)
    builder.ExportOutput(gripper_velocity.get_output_port(), PSM_MEASURED_CV)
    builder.ExportOutput(gravity.get_output_port_generalized_force(), PSM_FEEDFORWARD_JF)
    builder.ExportOutput(plant.get_state_output_port(mtm), MTM_MEASURED_JS)
    builder.ExportOutput(plant.get_net_actuation_output_port(mtm), MTM_MEASURED_JF)
    builder.ExportOutput(poses["mtm_handle_pose"].get_output_port(), MTM_MEASURED_CP)
    handle_velocity = builder.AddNamedSystem("mtm_handle_velocity", FrameVelocity(plant.GetFrameByName("handle", mtm)))
    builder.Connect(plant.get_body_poses_output_port(), handle_velocity.GetInputPort("body_poses"))
    builder.Connect(plant.get_body_spatial_velocities_output_port(),
                    handle_velocity.GetInputPort("body_spatial_velocities"))
    builder.ExportOutput(handle_velocity.get_output_port(), MTM_MEASURED_CV)
    builder.ExportOutput(poses["needle_pose"].get_output_port(), NEEDLE_MEASURED_CP)
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
        visualizer.set_name("meshcat_visualizer")
    diagram = builder.Build()
    diagram.set_name("dvrk_station")
    diagram._psm_control_plant = control_plant  # InverseDynamics holds a reference: keep the plant alive
    return diagram


def GetPlant(station: Diagram) -> MultibodyPlant:
    """The MultibodyPlant inside a station (or a diagram holding one named ``station``)."""
    try:
        return station.GetSubsystemByName("plant")
    except RuntimeError:
        return station.GetSubsystemByName("station").GetSubsystemByName("plant")


__all__ = ["MakeDvrkStation", "GetPlant", "plant_config", "FramePose", "HandleWrench", "X_W_MTM",
           "PSM_SERVO_JP", "PSM_MEASURED_JS", "PSM_MEASURED_JF", "PSM_MEASURED_CP", "PSM_MEASURED_CV", "PSM_FEEDFORWARD_JF", "MTM_SERVO_JF",
           "MTM_MEASURED_JS", "MTM_MEASURED_JF", "MTM_MEASURED_CP", "MTM_MEASURED_CV", "MTM_HANDLE_WRENCH", "NEEDLE_MEASURED_CP"]
