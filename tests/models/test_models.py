"""The PSM and MTM MultibodyPlant models."""

import os

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from drake_suture.kinematics import mtm, psm
from drake_suture.models import writer as model_writer
from drake_suture.station.arms import add_mtm, add_psm, models_dir


@pytest.mark.parametrize("name", sorted(model_writer.MODEL_FILES))
def test_committed_models_are_what_the_writer_writes(name):
    assert (models_dir() / name).read_text() == model_writer.MODEL_FILES[name](), (
        f"models/{name} is stale: run python models/writer.py models/")


def test_the_installed_package_ships_the_models_and_loads_them():
    """The model files live in the repository's top-level ``models/`` and are installed inside
    the package as ``drake_suture.models`` (CI installs the wheel, not the source tree): the
    installed copy is the one the station loads, and it is the repository's."""
    import subprocess
    import sys
    from importlib import resources
    from pathlib import Path

    import drake_suture.models

    shipped = Path(str(resources.files("drake_suture.models")))
    assert models_dir() == shipped == Path(drake_suture.models.__file__).resolve().parent
    assert {"package.xml", "psm.sdf", "mtm.sdf", "writer.py"} <= {p.name for p in shipped.iterdir()}
    repo_models = Path(__file__).resolve().parents[2] / "models"
    for name in ("package.xml", "psm.sdf", "mtm.sdf"):
        assert (shipped / name).read_bytes() == (repo_models / name).read_bytes(), name
    # a fresh interpreter outside the source tree builds both arms from the installed files
    code = ("from pydrake.math import RigidTransform; from pydrake.multibody.plant import MultibodyPlant;"
            "from drake_suture.station.arms import add_mtm, add_psm; p = MultibodyPlant(0.0);"
            "add_psm(p, RigidTransform()); add_mtm(p, RigidTransform()); p.Finalize();"
            "print(p.num_positions(), p.num_actuators())")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/", timeout=120)
    assert r.returncode == 0 and r.stdout.split() == ["13", "13"], r.stderr


def test_the_source_tree_run_in_place_finds_the_models():
    """``python -m drake_suture.cli`` in the repository's root imports the package's source ahead
    of the installed copy; the station then loads the repository's top-level models/."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    code = ("import drake_suture, pathlib; from drake_suture.station.arms import models_dir;"
            "from pydrake.math import RigidTransform; from pydrake.multibody.plant import MultibodyPlant;"
            "from drake_suture.station.arms import add_psm; p = MultibodyPlant(0.0); add_psm(p, RigidTransform());"
            "print(pathlib.Path(drake_suture.__file__).resolve().parent); print(models_dir())")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONSAFEPATH"}  # (the working folder first, as by hand)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    package, models = r.stdout.split()
    assert Path(package) == root / "drake_suture"  # (the source tree, as the cwd puts it first)
    assert Path(models) == root / "models"


@pytest.fixture(scope="module")
def arms():
    plant = MultibodyPlant(0.0)
    p = add_psm(plant, RigidTransform([0.0, 0.0, 0.2]))
    m = add_mtm(plant, RigidTransform([0.0, 1.0, 0.0]))
    plant.Finalize()
    return plant, p, m, plant.CreateDefaultContext()


def test_psm_joints_carry_the_papers_limits_and_pd_gains(arms):
    plant, p, _, _ = arms
    for i, name in enumerate(psm.JOINT_NAMES):
        joint = plant.GetJointByName(name, p)
        assert joint.position_lower_limits()[0] == pytest.approx(psm.LOWER_LIMITS[i])
        assert joint.position_upper_limits()[0] == pytest.approx(psm.UPPER_LIMITS[i])
    assert plant.num_actuated_dofs(p) == 6
    for a in plant.GetJointActuatorIndices(p):
        assert plant.get_joint_actuator(a).has_controller()
    for frame in ("rcm", "tool_tip", "gripper", "jaw_tip"):
        assert plant.HasFrameNamed(frame, p)


def test_gripper_frame_is_the_fixed_rotation_of_the_tool_tip(arms):
    plant, p, _, context = arms
    plant.SetPositions(context, p, [0.2, -0.1, 0.12, 0.7, 0.3, -0.4])
    X_TE = plant.CalcRelativeTransform(
        context, plant.GetFrameByName("tool_tip", p), plant.GetFrameByName("gripper", p)).GetAsMatrix4()
    np.testing.assert_allclose(X_TE[:3, :3], model_writer.R_TE, atol=1e-12)
    np.testing.assert_allclose(X_TE[:3, 3], [0, 0, model_writer.GRIPPER_DEPTH], atol=1e-12)


def test_mtm_forward_kinematics_matches_plant(arms):
    plant, _, m, context = arms
    rng = np.random.default_rng(0)
    base, handle = plant.GetFrameByName("mtm_base", m), plant.GetFrameByName("handle", m)
    for _ in range(50):
        q = rng.uniform(mtm.LOWER_LIMITS, mtm.UPPER_LIMITS)
        plant.SetPositions(context, m, q)
        X = plant.CalcRelativeTransform(context, base, handle).GetAsMatrix4()
        np.testing.assert_allclose(X, mtm.forward_kinematics(q), atol=1e-12)


def test_mtm_dynamics_are_real(arms):
    plant, _, m, context = arms
    rng = np.random.default_rng(1)
    v_idx = plant.GetVelocitiesFromArray(m, np.arange(plant.num_velocities()).astype(float)).astype(int)
    for _ in range(50):
        q = rng.uniform(mtm.LOWER_LIMITS, mtm.UPPER_LIMITS)
        plant.SetPositions(context, m, q)
        M = plant.CalcMassMatrix(context)[np.ix_(v_idx, v_idx)]
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        eig = np.linalg.eigvalsh(M)
        assert eig.min() > 1e-5  # includes the reflected rotor inertia (>= 4e-4 per joint)
        tau_g = plant.CalcGravityGeneralizedForces(context)[v_idx]
        assert np.linalg.norm(tau_g[:3]) > 0.5  # N·m: the arm has mass
    assert plant.num_actuated_dofs(m) == 7
    for i, name in enumerate(mtm.JOINT_NAMES):
        joint = plant.GetJointByName(name, m)
        assert joint.position_lower_limits()[0] == pytest.approx(mtm.LOWER_LIMITS[i])
        assert joint.position_upper_limits()[0] == pytest.approx(mtm.UPPER_LIMITS[i])
    masses = [plant.GetBodyByName(f"mtm_link{i}", m).default_mass() for i in range(1, 8)]
    assert masses == list(model_writer.MTM_MASSES)
    assert all(0.02 <= mass <= 1.0 for mass in masses)


#: The dVRK's maximum joint efforts (sawIntuitiveResearchKit's arm configuration).
DVRK_PSM_EFFORT = [3.32, 3.32, 9.88, 0.33, 0.25, 0.20]
DVRK_MTM_EFFORT = [1.86, 3.22, 1.96, 0.309, 0.097, 0.097, 0.0229]


def test_both_models_carry_the_dvrk_effort_limits(arms):
    plant, p, m, _ = arms
    for instance, expected in ((p, DVRK_PSM_EFFORT), (m, DVRK_MTM_EFFORT)):
        limits = [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices(instance)]
        assert limits == expected
    assert list(model_writer.DVRK_EFFORT_LIMITS["psm"]) == DVRK_PSM_EFFORT
    assert list(model_writer.DVRK_EFFORT_LIMITS["mtm"]) == DVRK_MTM_EFFORT


def test_mtm_distal_masses_and_damping_are_the_identified_ones(arms):
    """WPI-AIM/dvrk_dynamics_identification, data/mtm/dynamic_params/params.json (m of links 6-9, Fv)."""
    plant, _, m, _ = arms
    masses = [plant.GetBodyByName(f"mtm_link{i}", m).default_mass() for i in range(4, 8)]
    np.testing.assert_allclose(masses, [0.2078, 0.0660, 0.0500, 0.0200], atol=6e-4)
    damping = [plant.GetJointByName(name, m).default_damping() for name in mtm.JOINT_NAMES]
    np.testing.assert_allclose(damping, [0.0491, 0.0925, 0.0619, 0.0048, 0.0007, 0.0023, 0.0001], atol=2e-3)


def test_counterbalanced_links_keep_gravity_within_the_motors(arms):
    """Gravity alone needs at most 48 % (PSM) and 91 % (MTM, at the worst pose in range) of an actuator's limit."""
    plant, p, m, context = arms
    rng = np.random.default_rng(4)
    worst = {p: 0.0, m: 0.0}
    for _ in range(300):
        plant.SetPositions(context, p, rng.uniform(psm.LOWER_LIMITS, psm.UPPER_LIMITS))
        plant.SetPositions(context, m, rng.uniform(mtm.LOWER_LIMITS, mtm.UPPER_LIMITS))
        tau_g = plant.CalcGravityGeneralizedForces(context)
        for instance, limit in ((p, DVRK_PSM_EFFORT), (m, DVRK_MTM_EFFORT)):
            load = np.abs(plant.GetVelocitiesFromArray(instance, tau_g)) / limit
            worst[instance] = max(worst[instance], load.max())
    assert worst[p] < 0.5
    assert worst[m] < 0.95
