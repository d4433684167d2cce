"""The real MTM's twist stream, in loopback within one process: a peer on DDS plays an MTM whose
``measured_cv`` stops while its ``measured_cp`` goes on (a driver that drops the twist, or never
publishes it). The twin follows the received twist while it comes, and from 20 ms after the last
one it follows the pose alone (zero reference twist) — never the twist the hand has since left —
while the link stays live and the guidance is still published."""

import pytest

pytest.importorskip("cyclonedds", reason="the bridge's tests need the ros2 extra: pip install '.[ros2]'")

import random
import time

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_suture.bridge import messages as msg
from drake_suture.bridge.mtm import _V, STALE_AFTER, CrtkMtm, topics
from drake_suture.bridge.transport import Node
from drake_suture.kinematics.mtm import X_W_MTM

PERIOD = 0.005
CV_UNTIL = 0.05   # the twist stream stops after this tick [s]
END = 0.12
SPEED = np.array([0.04, -0.02, 0.01])  # the handle's velocity in the arm's base frame [m/s]


def _wait(condition, what, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"loopback DDS: {what} within {timeout} s")
        time.sleep(0.001)


@pytest.fixture
def link():
    domain = random.Random().randint(1, 100)
    peer, node = Node(domain), Node(domain)
    try:
        T = topics("MTMR")
        builder = DiagramBuilder()
        mtm = builder.AddSystem(CrtkMtm(node, period=PERIOD))
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        mtm_context = mtm.GetMyContextFromRoot(context)
        X_start = X_W_MTM.multiply(RigidTransform([0.0, 0.0, -0.3]))
        mtm.GetInputPort("handle_pose").FixValue(mtm_context, X_start)
        mtm.GetInputPort("handle_velocity").FixValue(mtm_context, np.zeros(6))
        mtm.GetInputPort("rendered_wrench").FixValue(mtm_context, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        for name, kind in (("operator_present", msg.Joy), ("measured_cp", msg.PoseStamped),
                           ("measured_cv", msg.TwistStamped)):
            peer.writer(T[name], kind)
            _wait(lambda: peer.matched(T[name]) >= 1, f"the bridge's {name} reader matched")
        yield peer, node, T, diagram, context, mtm, mtm_context
    finally:
        peer.close()
        node.close()


def test_a_stopped_twist_stream_zeroes_the_twins_reference_twist_and_keeps_the_link(link):
    peer, node, T, diagram, context, mtm, mtm_context = link
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    R_WB = X_W_MTM.rotation().matrix()
    p0 = np.array([0.0, 0.0, -0.3])
    cp_reader, cv_reader = node.reader(T["measured_cp"], msg.PoseStamped), node.reader(T["measured_cv"], msg.TwistStamped)
    rows = []
    for k in range(1, int(round(END / PERIOD)) + 1):
        t = k * PERIOD
        if k == 1:
            peer.write(T["operator_present"], msg.Joy(header=msg.header(t), buttons=[1]))
        p = p0 + SPEED * t
        peer.write(T["measured_cp"], msg.PoseStamped(header=msg.header(t), pose=msg.Pose(
            position=msg.Point(*p), orientation=msg.Quaternion(0.0, 0.0, 0.0, 1.0))))
        twist = t <= CV_UNTIL + 1e-9
        if twist:
            peer.write(T["measured_cv"], msg.TwistStamped(header=msg.header(t), twist=msg.Twist(
                linear=msg.Vector3(*SPEED), angular=msg.Vector3(0.0, 0.0, 0.0))))
        # (the samples are in the bridge's readers before the tick takes them)
        _wait(lambda: len(cp_reader.read(N=10)) > 0, "the pose sample arrived")
        if twist:
            _wait(lambda: len(cv_reader.read(N=10)) > 0, "the twist sample arrived")
        simulator.AdvanceTo(t + 1e-6)
        x = mtm_context.get_discrete_state(0).get_value()
        live = mtm.GetOutputPort("operator_present").Eval(mtm_context)[0]
        published = mtm.GetOutputPort("published_wrench").Eval(mtm_context)
        rows.append((t, np.array(x[_V]), live, np.array(published)))
    moving = np.r_[R_WB @ SPEED, 0.0, 0.0, 0.0]
    for t, V, live, published in rows:
        assert live == 1.0, f"the link dropped at t={t:.3f} s with the pose stream fresh"
        np.testing.assert_allclose(published, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # the guidance still goes out
        if t <= CV_UNTIL + 1e-9:
            np.testing.assert_allclose(V, moving, atol=1e-12)  # the received twist, in the world
        elif t - CV_UNTIL >= STALE_AFTER - 1e-9:
            assert np.all(V == 0.0), f"a stale twist {V} drives the twin at t={t:.3f} s"
    assert any(t - CV_UNTIL >= STALE_AFTER for t, *_ in rows)
