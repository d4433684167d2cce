"""NeedleTracker: camera rate, latency, seeded noise, dropouts."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.common.value import AbstractValue

from drake_suture.systems.tracker import NeedleTracker, TrackerConfig


def make(config, moving=True):
    from pydrake.systems.framework import LeafSystem

    plant = MultibodyPlant(0.0)
    body = plant.AddRigidBody("needle", SpatialInertia.SolidSphereWithMass(0.001, 0.01))
    plant.Finalize()

    class MovingPose(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareAbstractOutputPort("poses", lambda: AbstractValue.Make([RigidTransform()] * 2), self._calc)

        def _calc(self, context, output):
            t = context.get_time()
            X = RigidTransform(RollPitchYaw(0, 0, 0.5 * t), [0.1 * t if moving else 0.0, 0.0, 0.0])
            output.set_value([RigidTransform(), X])

    builder = DiagramBuilder()
    src = builder.AddSystem(MovingPose())
    tracker = builder.AddSystem(NeedleTracker(body, config))
    builder.Connect(src.get_output_port(), tracker.GetInputPort("body_poses"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return diagram, tracker, context


def estimate(diagram, tracker, context, t):
    Simulator(diagram, context).AdvanceTo(t)
    tc = tracker.GetMyContextFromRoot(context)
    return tracker.GetOutputPort("needle_pose_estimate").Eval(tc), tracker.GetOutputPort("estimate_age").Eval(tc)[0]


def test_samples_at_camera_rate_with_latency():
    cfg = TrackerConfig(period=0.033, latency=0.066)
    diagram, tracker, context = make(cfg)
    X, age = estimate(diagram, tracker, context, 0.5)
    # the last frame at or before 0.5 s is k = 15 (0.495 s); delivered is the one
    # captured two frames earlier (0.429 s)
    assert X.translation()[0] == pytest.approx(0.1 * 0.429, abs=1e-12)
    assert age == pytest.approx(0.5 - 0.429, abs=1e-12)


def test_noise_is_seeded_and_of_the_stated_size():
    cfg = TrackerConfig(position_noise=0.001, rotation_noise=0.01, seed=3)
    errs = []
    for seed in (3, 3, 4):
        cfg.seed = seed
        diagram, tracker, context = make(cfg, moving=False)
        X, _ = estimate(diagram, tracker, context, 0.3)
        errs.append(X.translation().copy())
    np.testing.assert_array_equal(errs[0], errs[1])  # same seed, same noise
    assert not np.allclose(errs[0], errs[2])
    # over many frames the spread matches the standard deviation
    diagram, tracker, context = make(TrackerConfig(position_noise=0.001, seed=0), moving=False)
    sim = Simulator(diagram, context)
    tc = tracker.GetMyContextFromRoot(context)
    samples = []
    for k in range(1, 301):
        sim.AdvanceTo(0.033 * k + 0.001)
        samples.append(tracker.GetOutputPort("needle_pose_estimate").Eval(tc).translation().copy())
    assert np.std(np.array(samples)) == pytest.approx(0.001, rel=0.1)


def test_dropout_holds_the_last_estimate_and_reports_its_age():
    cfg = TrackerConfig(dropouts=[[0.2, 0.7]])
    diagram, tracker, context = make(cfg)
    X, age = estimate(diagram, tracker, context, 0.6)
    assert X.translation()[0] == pytest.approx(0.1 * 0.198, abs=1e-12)  # last frame before 0.2 s
    assert age == pytest.approx(0.6 - 0.198, abs=1e-12)
    X, age = estimate(diagram, tracker, context, 0.75)
    assert age < 0.034


@pytest.mark.parametrize("kwargs, match", [
    (dict(period=0.0), "tracker.period"),
    (dict(latency=0.05), "multiple of tracker.period"),
    (dict(position_noise=-1.0), "position_noise"),
    (dict(dropouts=[[0.5, 0.2]]), "dropouts"),
])
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrackerConfig(**kwargs).validate()

