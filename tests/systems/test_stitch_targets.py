"""The stitch's planned tool-tip poses and twists on arrays equal the per-sample formulas."""

import numpy as np
import pytest

from drake_suture.diagram import MakeSutureDiagram
from drake_suture.kinematics.spatial import matrix_of_pose12
from drake_suture.scenario import LoadScenario


@pytest.mark.parametrize("name", ["exp1", "exp3_dvrk"])
def test_the_plans_targets_on_arrays_equal_the_per_sample_ones(name):
    executor = MakeSutureDiagram(LoadScenario(scenario_name=name)).GetSubsystemByName("stitch_executor")
    s = np.linspace(0.0, 1.0, 201)
    for z in ([0.0, 0.0], [0.35, -1.2], [0.8, 1.5]):
        X, V = executor._targets(s, np.array(z))
        assert X.shape == (201, 4, 4) and V.shape == (201, 6)
        for k, sk in enumerate(s.tolist()):
            X_0T, V_T, _ = executor._target(sk, np.array(z), 1.0)
            np.testing.assert_allclose(X[k], matrix_of_pose12(X_0T), rtol=0, atol=1e-15)
            np.testing.assert_allclose(V[k], V_T, rtol=0, atol=1e-15)
