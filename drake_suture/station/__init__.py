"""The dVRK station: the simulated hardware, behind CRTK-named ports.

``MakeDvrkStation(scenario)`` builds what stands in for the robot — one discrete
MultibodyPlant (SAP, ``lagged``) holding the PSM, the MTM and the needle — and
exports the hardware interface under the names of the dVRK's CRTK clients
(``measured_js``, ``servo_jp``, ``servo_jf``, ``measured_cp``), as Drake's
``MakeHardwareStation`` exports its drivers' ports. The task systems
(:func:`drake_suture.diagram.MakeSutureDiagram`) sit on top; a real arm could stand
behind the same ports.

Inside: the PSM is position controlled by the plant's implicit joint PD (the gains
in ``models/psm.sdf``) with gravity feedforward from Drake's C++ ``InverseDynamics``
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

Subsystems: ``plant``, ``scene_graph``, ``psm_gravity``, ``handle_wrench``, ``sensors`` (the
``measured_cp`` / ``measured_cv`` outputs) and ``meshcat_visualizer`` when a Meshcat is given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import (AddMultibodyPlant, ExternallyAppliedSpatialForce, MultibodyPlant,
                                     MultibodyPlantConfig)
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, ValueProducer

from drake_suture.station.arms import add_mtm, add_psm
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.station.needle import NeedleHandles, add_needle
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


class StationSensors(LeafSystem):
    """The station's Cartesian measurements: named frames' poses and twists, from the plant's state.

    One input, ``plant_state`` (the plant's whole ``[q; v]``), and for each ``(name, frame)`` of
    ``poses`` an output ``name`` (RigidTransform, the frame in the world) and for each of
    ``velocities`` an output ``name`` (6, ``[v; ω]`` world: the spatial velocity of the frame's
    origin). The state is set once per change into a per-Context plant Context (a cache entry on
    the input), whose kinematics every output then reads: the frame poses and velocities are
    the plant's own ``CalcPoseInWorld`` / ``CalcSpatialVelocityInWorld``, and only the outputs
    someone evaluates are computed (the handle's at 1 kHz, the gripper's and needle's at the
    supervisor's 5 ms ticks) — without copying every body's pose out of the plant.
    """

    def __init__(self, plant: MultibodyPlant, poses: dict, velocities: dict):
        super().__init__()
        self._plant = plant
        self._state = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        # (a plant Context per system Context, written when the state changes: cf. systems/scratch.py)
        self._synced = self.DeclareCacheEntry(
            "plant context at the state",
            ValueProducer(allocate=lambda: AbstractValue.Make(plant.CreateDefaultContext()), calc=self._sync),
            prerequisites_of_calc={self._state.ticket()})
        ticket = {self._synced.ticket()}
        for name, frame in poses.items():
            self.DeclareAbstractOutputPort(name, lambda: AbstractValue.Make(RigidTransform()),
                                           self._pose_calc(frame), prerequisites_of_calc=ticket)
        for name, frame in velocities.items():
            self.DeclareVectorOutputPort(name, 6, self._velocity_calc(frame), prerequisites_of_calc=ticket)

    def _sync(self, context, value):
        self._plant.SetPositionsAndVelocities(value.get_mutable_value(), self._state.Eval(context))

    def _pose_calc(self, frame):
        def calc(context, output):
            output.set_value(frame.CalcPoseInWorld(self._synced.Eval(context)))
        return calc

    def _velocity_calc(self, frame):
        def calc(context, output):
            V = frame.CalcSpatialVelocityInWorld(self._synced.Eval(context)).get_coeffs()  # [ω; v]
            output.SetFromVector([V[3], V[4], V[5], V[0], V[1], V[2]])
        return calc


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
        if not all(map(math.isfinite, w.tolist())):
            raise ValueError(f"mtm.handle_wrench is not finite: {np.asarray(w).tolist()}")
        self._force.F_Bq_W = SpatialForce(w[3:], w[:3])
        output.set_value([self._force])  # (copied into the output value)


@dataclass(frozen=True)
class StationHandles:
    """A built station and the parts of it a caller reaches into (the plant's Context, the
    visualizer's recording) without looking them up by name."""

    diagram: Diagram
    plant: MultibodyPlant
    psm: ModelInstanceIndex
    mtm: ModelInstanceIndex
    needle: NeedleHandles
    visualizer: object = None  #: the MeshcatVisualizer, when a Meshcat was given


def MakeDvrkStation(scenario, meshcat=None) -> Diagram:
    """The simulated dVRK (PSM, MTM, needle) with CRTK-named ports (see the module docstring).

    Args:
      scenario: a :class:`~drake_suture.scenario.SutureScenario` (validated here; its scene
        places the PSM and the needle; ``plant_time_step`` sets the plant's step).
      meshcat: an optional Meshcat; a ``MeshcatVisualizer`` is added for it.
    """
    return BuildDvrkStation(scenario, meshcat).diagram


def BuildDvrkStation(scenario, meshcat=None) -> StationHandles:
    """:func:`MakeDvrkStation`'s station with its :class:`StationHandles`."""
    from drake_suture.scenario import SutureScenario, needle_rest_pose

    if not isinstance(scenario, SutureScenario):
        raise TypeError(f"scenario must be a drake_suture.scenario.SutureScenario (e.g. "
                        f"LoadScenario(scenario_name='exp3')); got {type(scenario).__name__}")
    scenario.validate()
    scene = scenario.resolved_scene()
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(plant_config(scenario.plant_time_step), builder)
    psm = add_psm(plant, scene.X_W_RCM, limits=scenario.joint_limits())
    mtm = add_mtm(plant, X_W_MTM)
    needle = add_needle(plant, psm, scene.radius, needle_rest_pose(scene))
    plant.Finalize()

    # PSM gravity feedforward in C++ on a PSM-only control plant (the same model file).
    control_plant = MultibodyPlant(0.0)
    add_psm(control_plant, scene.X_W_RCM, limits=scenario.joint_limits())
    control_plant.Finalize()
    if not np.array_equal(instance_actuation_selector(plant, psm), np.eye(plant.num_velocities(psm))):
        raise ValueError("the PSM model's actuators must follow its joint order")  # (true of models/psm.sdf)
    gravity = builder.AddNamedSystem("psm_gravity", InverseDynamics(
        control_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    builder.Connect(plant.get_state_output_port(psm), gravity.get_input_port_estimated_state())
    builder.Connect(gravity.get_output_port_generalized_force(), plant.get_actuation_input_port(psm))

    wrench = builder.AddNamedSystem("handle_wrench", HandleWrench(plant.GetFrameByName("handle", mtm)))
    builder.Connect(wrench.get_output_port(), plant.get_applied_spatial_force_input_port())
    sensors = builder.AddNamedSystem("sensors", StationSensors(
        plant,
        poses={PSM_MEASURED_CP: plant.GetFrameByName("gripper", psm), MTM_MEASURED_CP: plant.GetFrameByName("handle", mtm),
               NEEDLE_MEASURED_CP: plant.GetBodyByName("needle").body_frame()},
        velocities={PSM_MEASURED_CV: plant.GetFrameByName("gripper", psm),
                    MTM_MEASURED_CV: plant.GetFrameByName("handle", mtm)}))
    builder.Connect(plant.get_state_output_port(), sensors.get_input_port())
    builder.ExportInput(plant.get_desired_state_input_port(psm), PSM_SERVO_JP)
    builder.ExportInput(plant.get_actuation_input_port(mtm), MTM_SERVO_JF)
    builder.ExportInput(wrench.get_input_port(), MTM_HANDLE_WRENCH)
    builder.ExportOutput(plant.get_state_output_port(psm), PSM_MEASURED_JS)
    builder.ExportOutput(plant.get_net_actuation_output_port(psm), PSM_MEASURED_JF)
    builder.ExportOutput(sensors.GetOutputPort(PSM_MEASURED_CP), PSM_MEASURED_CP)
    builder.ExportOutput(sensors.GetOutputPort(PSM_MEASURED_CV), PSM_MEASURED_CV)
    builder.ExportOutput(gravity.get_output_port_generalized_force(), PSM_FEEDFORWARD_JF)
    builder.ExportOutput(plant.get_state_output_port(mtm), MTM_MEASURED_JS)
    builder.ExportOutput(plant.get_net_actuation_output_port(mtm), MTM_MEASURED_JF)
    builder.ExportOutput(sensors.GetOutputPort(MTM_MEASURED_CP), MTM_MEASURED_CP)
    builder.ExportOutput(sensors.GetOutputPort(MTM_MEASURED_CV), MTM_MEASURED_CV)
    builder.ExportOutput(sensors.GetOutputPort(NEEDLE_MEASURED_CP), NEEDLE_MEASURED_CP)
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
        visualizer.set_name("meshcat_visualizer")
    diagram = builder.Build()
    diagram.set_name("dvrk_station")
    diagram._psm_control_plant = control_plant  # InverseDynamics holds a reference: keep the plant alive
    return StationHandles(diagram=diagram, plant=plant, psm=psm, mtm=mtm,
                          needle=needle, visualizer=visualizer)


def GetPlant(station: Diagram) -> MultibodyPlant:
    """The MultibodyPlant inside a station (or a diagram holding one named ``station``)."""
    try:
        return station.GetSubsystemByName("plant")
    except RuntimeError:
        return station.GetSubsystemByName("station").GetSubsystemByName("plant")


__all__ = ["MakeDvrkStation", "BuildDvrkStation", "StationHandles", "GetPlant", "plant_config", "StationSensors", "HandleWrench", "X_W_MTM",
           "PSM_SERVO_JP", "PSM_MEASURED_JS", "PSM_MEASURED_JF", "PSM_MEASURED_CP", "PSM_MEASURED_CV", "PSM_FEEDFORWARD_JF", "MTM_SERVO_JF",
           "MTM_MEASURED_JS", "MTM_MEASURED_JF", "MTM_MEASURED_CP", "MTM_MEASURED_CV", "MTM_HANDLE_WRENCH", "NEEDLE_MEASURED_CP"]
