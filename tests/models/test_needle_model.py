"""The needle body in the plant: held before the grasp, rigid in the jaws after."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_suture.station.arms import add_psm
from drake_suture.kinematics.needle import grasp_transform, project_grasp
from drake_suture.station.needle import close_gripper, needle_spatial_inertia, place_free_needle
from drake_suture.station.needle import add_needle
from drake_suture.scenario import LoadScenario
from drake_suture.station import plant_config


def test_project_grasp_round_trip_and_offsets():
    r = 0.11
    rng = np.random.default_rng(0)
    for _ in range(50):
        z = rng.uniform([0, -np.pi / 2], [1, np.pi / 2])
        z_p, e_p, e_a = project_grasp(grasp_transform(z, r), r)
        np.testing.assert_allclose(z_p, z, atol=1e-12)
        assert e_p < 1e-12 and e_a < 1e-7
    X = grasp_transform([0.3, 0.2], r)
    X[:3, 3] += 0.001 * X[:3, 0]  # 1 mm along the approach axis
    z_p, e_p, _ = project_grasp(X, r)
    assert e_p == pytest.approx(0.001, rel=1e-6)
    # above the needle's diameter the nearest point is an end
    X = np.eye(4)
    X[:3, 3] = [0, -0.05, 0.02]
    assert project_grasp(X, r)[0][0] == 0.0


def test_needle_mass_properties():
    M = needle_spatial_inertia(0.11)
    # steel half ring of 0.5 mm wire radius: m = rho * pi a^2 * pi r
    assert M.get_mass() == pytest.approx(7850 * np.pi * 0.0005**2 * np.pi * 0.11)
    # centre of mass of a half circle: 2r/pi from the centre, along -z_N
    np.testing.assert_allclose(M.get_com(), [0, 0, -2 * 0.11 / np.pi], atol=1e-4)


def test_needle_is_held_then_moves_rigidly_with_the_jaws():
    scene = LoadScenario(scenario_name="exp3").scene
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(plant_config(), builder)
    psm = add_psm(plant, scene.X_W_RCM)
    X_WN0 = RigidTransform(RollPitchYaw(0.2, 0.1, 0.3), [0.03, -0.08, -0.1])
    needle = add_needle(plant, psm, scene.radius, X_WN0)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(context)
    q0 = np.array([0.1, 0.1, 0.15, 0.2, 0.1, 0.1])
    plant.SetPositions(pc, psm, q0)
    place_free_needle(pc, needle, X_WN0)
    plant.get_desired_state_input_port(psm).FixValue(pc, np.r_[q0 + 0.1, np.zeros(6)])
    plant.get_actuation_input_port(psm).FixValue(pc, np.zeros(6))
    sim = Simulator(diagram, context)
    sim.AdvanceTo(0.3)
    # the jaws moved; the needle stayed (within the weld constraint's compliance)
    X = plant.EvalBodyPoseInWorld(pc, needle.body)
    assert np.linalg.norm(X.translation() - X_WN0.translation()) < 2e-4
    z = np.array([0.4, -0.3])
    close_gripper(plant, pc, needle, z)
    plant.get_desired_state_input_port(psm).FixValue(pc, np.r_[q0 - 0.1, np.zeros(6)])
    sim.AdvanceTo(0.8)
    X_WE = plant.GetFrameByName("gripper", psm).CalcPoseInWorld(pc)
    X_WN = plant.EvalBodyPoseInWorld(pc, needle.body)
    np.testing.assert_allclose((X_WN.inverse() @ X_WE).GetAsMatrix4(), grasp_transform(z, scene.radius), atol=1e-9)
