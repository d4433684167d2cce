"""The MTM impedance law, discrete hold and momentum observer compiled on the arm's chain model,
against the same controller and observer evaluating the MultibodyPlant itself."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant

from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.scenario.config import WrenchLimits
from drake_suture.station.arms import add_mtm
from drake_suture.systems.mapping import MTM_HOME
from drake_suture.systems.mtm_impedance import ImpedanceGains, MtmImpedanceController
from drake_suture.systems.observer import ForceObserver


def _plant():
    plant = MultibodyPlant(0.0)
    mtm = add_mtm(plant, X_W_MTM)
    plant.Finalize()
    return plant, mtm


def _pair(limits):
    plant, mtm = _plant()
    gains = ImpedanceGains(M_d=[1.5] * 3 + [0.015] * 3, K_p=[100.0] * 3 + [1.0] * 3, K_d=[20.0] * 3 + [0.2] * 3,
                           null_space_stiffness=3.0)
    compiled, reference = (MtmImpedanceController(plant, mtm, gains=gains, limits=limits, plant_time_step=0.001)
                           for _ in range(2))
    reference._chain = None  # (the plant's own calls)
    assert compiled._chain is not None
    return compiled, reference


def _close(a, b, rtol=1e-10):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert np.max(np.abs(a - b)) <= rtol * max(np.max(np.abs(b)), 1e-6), (a, b)


@pytest.mark.parametrize("limited", [False, True])
def test_the_compiled_law_is_the_plants(limited):
    """At 25 random states near home (joints ±0.5 rad, speeds ±2 rad/s), targets up to 3 cm and
    0.8 rad away, hand wrenches of a few N, velocity offsets and a previous rendered wrench: the
    commanded acceleration, the torque and the rendered wrench (with the wrench limits' magnitude
    and rate bounds biting when ``limited``) equal the plant's to 1e-10 of their size."""
    limits = WrenchLimits(max_force=2.0, max_force_rate=50.0, max_torque=0.05, max_torque_rate=1.0) if limited \
        else None
    compiled, reference = _pair(limits)
    rng = np.random.default_rng(7)
    bound = 0
    for _ in range(25):
        q = MTM_HOME + rng.uniform(-0.5, 0.5, 7)
        v = rng.uniform(-2.0, 2.0, 7)
        X = compiled.kinematics(q, v)[0]
        X_d = X @ RigidTransform(RollPitchYaw(*rng.uniform(-0.45, 0.45, 3)), rng.uniform(-0.03, 0.03, 3)).GetAsMatrix4()
        w_h = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-0.05, 0.05, 3)]
        w_prev = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-0.02, 0.02, 3)]
        offset = rng.uniform(-1e-3, 1e-3, 7)
        for kwargs in ({}, {"w_prev": w_prev, "velocity_offset": offset}):
            _close(compiled.compute(q, v, X_d, w_h, return_acceleration=True, **kwargs),
                   reference.compute(q, v, X_d, w_h, return_acceleration=True, **kwargs))
            for clip in (False, True):
                got, want = (c.compute(q, v, X_d, w_h, clip=clip, **kwargs) for c in (compiled, reference))
                _close(got[0], want[0])
                _close(got[1], want[1])
                np.testing.assert_array_equal(got[2], want[2])
        if limited:
            bound += np.linalg.norm(want[1][:3]) >= 2.0 - 1e-9 or np.linalg.norm(want[1][:3] - w_prev[:3]) >= 0.25 - 1e-9
    assert not limited or bound >= 10, bound  # (the bounds did bite)


def test_the_compiled_discrete_hold_is_the_plants():
    """Five 1 ms steps of the discrete plant's model under a held torque and a hand wrench: the
    velocity at the end equals the plant-evaluated hold's to 1e-10."""
    compiled, reference = _pair(None)
    rng = np.random.default_rng(11)
    for _ in range(10):
        q, v = MTM_HOME + rng.uniform(-0.5, 0.5, 7), rng.uniform(-2.0, 2.0, 7)
        u = rng.uniform(-0.3, 0.3, 7)
        w_h = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-0.05, 0.05, 3)]
        _close(compiled._discrete_hold(q, v, u, w_h, 5), reference._discrete_hold(q, v, u, w_h, 5))


def test_the_compiled_observer_is_the_plants():
    """The momentum observer's update, compiled and plant-evaluated, over 50 random samples fed
    alike (from a zero integral): the integral, the residual and the wrench estimate agree to 1e-9
    of their size."""
    plant, mtm = _plant()
    observers = [ForceObserver(plant, mtm) for _ in range(2)]
    observers[1]._chain = None
    assert observers[0]._chain is not None
    contexts = [o.CreateDefaultContext() for o in observers]
    rng = np.random.default_rng(5)
    for k in range(50):
        x = np.r_[MTM_HOME + rng.uniform(-0.5, 0.5, 7), rng.uniform(-2.0, 2.0, 7) if k % 7 else np.zeros(7)]
        u = rng.uniform(-0.3, 0.3, 7)
        outs = []
        for o, c in zip(observers, contexts):
            o.GetInputPort("mtm_state").FixValue(c, x)
            o.GetInputPort("mtm_torque").FixValue(c, u)
            state = c.get_mutable_discrete_state()
            o._update(c, state)
            outs.append([state.get_vector(i).CopyToVector() for i in range(3)])
        for a, b in zip(*outs):
            _close(a, b, 1e-9)


@pytest.mark.parametrize("hold_compensation", [True, False])
def test_the_compiled_update_is_the_plants(hold_compensation):
    """The controller's whole 5 ms update (delay and hold compensation, wrench limits), compiled and
    plant-evaluated, from 15 random states with a torque rate left by the previous hold: the torque,
    its demand, the rendered wrench and the rate agree to 1e-9 of their size."""
    limits = WrenchLimits(max_force=4.0, max_force_rate=100.0, max_torque=0.1, max_torque_rate=2.0)
    plant, mtm = _plant()
    controllers = [MtmImpedanceController(plant, mtm, limits=limits, plant_time_step=0.001,
                                          hold_compensation=hold_compensation) for _ in range(2)]
    controllers[1]._chain = None
    rng = np.random.default_rng(13)
    for _ in range(15):
        q, v = MTM_HOME + rng.uniform(-0.5, 0.5, 7), rng.uniform(-1.0, 1.0, 7)
        X = controllers[0].kinematics(q, v)[0]
        X_d = RigidTransform(X @ RigidTransform(RollPitchYaw(*rng.uniform(-0.3, 0.3, 3)),
                                                rng.uniform(-0.02, 0.02, 3)).GetAsMatrix4())
        w_h = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-0.05, 0.05, 3)]
        rate = rng.uniform(-5, 5, 7)
        results = []
        for c in controllers:
            context = c.CreateDefaultContext()
            c.GetInputPort("mtm_state").FixValue(context, np.r_[q, v])
            c.GetInputPort("handle_pose_desired").FixValue(context, X_d)
            c.GetInputPort("human_wrench").FixValue(context, w_h)
            context.get_mutable_discrete_state(c._rate_state).SetFromVector(rate)
            state = context.get_mutable_discrete_state()
            c._update(context, state)
            results.append([state.get_vector(i).CopyToVector() for i in range(state.num_groups())])
        for a, b in zip(*results):
            _close(a, b, 1e-9)


def test_bad_values_take_the_python_path_and_its_fault_handling():
    """A NaN state in the observer gives a NaN estimate (as the plant-evaluated path), not an error;
    an overflowing hand wrench in the controller's update is its fault (zero torque, the flag), not
    an error from the compiled LAPACK calls."""
    plant, mtm = _plant()
    observer = ForceObserver(plant, mtm)
    c = observer.CreateDefaultContext()
    observer.GetInputPort("mtm_state").FixValue(c, np.r_[MTM_HOME, np.nan, np.zeros(6)])
    observer.GetInputPort("mtm_torque").FixValue(c, np.zeros(7))
    state = c.get_mutable_discrete_state()
    with np.errstate(all="ignore"):
        observer._update(c, state)
    assert np.all(np.isnan(state.get_vector(2).CopyToVector()))
    controller = MtmImpedanceController(plant, mtm, plant_time_step=0.001)
    c = controller.CreateDefaultContext()
    controller.GetInputPort("mtm_state").FixValue(c, np.r_[MTM_HOME, np.zeros(7)])
    controller.GetInputPort("handle_pose_desired").FixValue(c, RigidTransform(controller.kinematics(MTM_HOME,
                                                                                                   np.zeros(7))[0]))
    controller.GetInputPort("human_wrench").FixValue(c, np.full(6, 1e308))
    state = c.get_mutable_discrete_state()
    with np.errstate(all="ignore"):  # (the overflow's own warnings)
        controller._update(c, state)
    assert controller.GetOutputPort("input_fault").Eval(c)[0] == 1.0
    np.testing.assert_array_equal(controller.GetOutputPort("mtm_torque").Eval(c), np.zeros(7))


def _follower_reference(f, X_WM, V_WM, q_prev, prev):
    """The follower's update in plain Python floats, from its parts: the forward map and the tool tip
    (``PsmFollower._forward_map``), ``psm.ik_pose``, ``psm.jacobian_at``, a NumPy DLS solve and the
    command's bounds as the module docstring states them. Returns (q_ik, desired, sat, unreachable)."""
    from drake_suture.kinematics import psm
    from drake_suture.kinematics.spatial import pose12
    from drake_suture.systems.psm_follower import COMMAND_TIME_CONSTANT

    X_0T, V_0T = f._forward_map(pose12(X_WM), V_WM.tolist())
    q, frames, _ = psm.ik_pose(X_0T, q_prev.tolist())
    if frames is None:
        return q_prev, np.r_[prev[:6], np.zeros(6)], None, 1.0
    J = psm.jacobian_at(frames, frames[6][9:])
    qdot = J.T @ np.linalg.solve(J @ J.T + f._damping ** 2 * np.eye(6), V_0T)
    h, q_cmd, v_cmd, sat = f._period, [], [], []
    for i, (lo, hi, v_max, v_cap, dv) in enumerate(f._joint_bounds):
        q_i = min(max(q[i], lo), hi)
        qd = 0.0 if q_i != q[i] else min(max(qdot[i], -v_max), v_max)
        v_goal = min(max(qd + (q_i - prev[i] - h * qd) / COMMAND_TIME_CONSTANT, -v_cap), v_cap)
        v_new = min(max(v_goal, prev[6 + i] - dv), prev[6 + i] + dv)
        q_new = min(max(prev[i] + h * v_new, lo), hi)
        q_cmd.append(q_new)
        v_cmd.append((q_new - prev[i]) / h)
        sat.append(1.0 if q_i != q[i] else 0.0)
    return np.array(q), np.array(q_cmd + v_cmd), np.array(sat), 0.0


def test_the_compiled_follower_is_the_python_follower():
    """The PSM follower's compiled 1 ms update from the measured handle pose and twist against its
    plain-float parts (:func:`_follower_reference`), over 300 random handle poses around the MTM's
    home (±4 cm, ±0.6 rad; twists up to 0.3 m/s, 3 rad/s) from random previous solutions and
    commands on two joint-limit sets: the IK solution, the command and the saturation flags agree
    to 1e-12 (the same operations; libm's last bit may differ), and the joint limits bite."""
    from pydrake.math import RigidTransform as RT

    from drake_suture.kinematics import psm
    from drake_suture.scenario import LoadScenario
    from drake_suture.systems.mapping import mtm_handle_pose
    from drake_suture.systems.psm_follower import PsmFollower

    scene = LoadScenario(scenario_name="exp3").scene
    rng = np.random.default_rng(17)
    saturated = 0
    home = mtm_handle_pose(MTM_HOME)
    for limits in (psm.PAPER, psm.DVRK):
        f = PsmFollower(scene, limits=limits)
        for _ in range(150):
            X = home @ RigidTransform(RollPitchYaw(*rng.uniform(-0.6, 0.6, 3)), rng.uniform(-0.04, 0.04, 3)).GetAsMatrix4()
            V = np.r_[rng.uniform(-0.3, 0.3, 3), rng.uniform(-3, 3, 3)]
            q_prev = rng.uniform(-1.0, 1.0, 6) * [1, 1, 0, 3, 1, 1] + [0, 0, 0.12, 0, 0, 0]
            prev = np.r_[q_prev + rng.normal(0, 0.01, 6), rng.uniform(-0.1, 0.1, 6)]
            c = f.CreateDefaultContext()
            f.GetInputPort("handle_pose").FixValue(c, RT(X))
            f.GetInputPort("handle_velocity").FixValue(c, V)
            c.get_mutable_discrete_state(f._q_ik).SetFromVector(q_prev)
            c.get_mutable_discrete_state(f._desired).SetFromVector(prev)
            state = c.get_mutable_discrete_state()
            f._update(c, state)
            q_ik, desired, sat, unreachable = _follower_reference(f, X, V, q_prev, prev)
            assert state.get_vector(int(f._unreachable))[0] == unreachable
            np.testing.assert_allclose(state.get_vector(int(f._q_ik)).CopyToVector(), q_ik, rtol=0, atol=1e-12)
            np.testing.assert_allclose(state.get_vector(int(f._desired)).CopyToVector(), desired, rtol=0, atol=1e-12)
            if sat is not None:
                np.testing.assert_array_equal(state.get_vector(int(f._sat)).CopyToVector(), sat)
                saturated += sat.sum() > 0
    assert saturated > 20, saturated  # (the limits did bite)
