"""The guided operator's compliance, on the whole diagram: it yields along the needle.

For c in {0, 0.25, 0.5, 0.75, 1} the guided operator of exp3 grasps the needle, and the grasp it
closes on moves monotonically from its intended grasp (c = 0) to the optimizer's z* (c = 1): its
projection on the segment z_i → z* grows with c, and it stays near that segment (the goal moves
along the manifold, not through the space between the needle and the cue's target).
"""

import numpy as np
import pytest

from drake_suture.run import run_scenario
from drake_suture.study import resolve_scenario

COMPLIANCES = (0.0, 0.25, 0.5, 0.75, 1.0)
# a short stitch and settle: only the reach and the grasp are looked at (z* does not depend on them); a hand
# of 30 N·s/m translational damping, inside the study's U[20, 50] (at the default 10 a low-compliance
# operator holding its grasp against the saturated guidance wobbles, and its pinch closes on nothing)
SHORT = "scene: {stitch_duration: 0.1}\nsettle_time: 0.05\n"


@pytest.fixture(scope="module")
def grasps():
    out = {}
    for c in COMPLIANCES:
        s = run_scenario(resolve_scenario("exp3", SHORT + f"operator: {{compliance: {c}, damping: [30.0, 0.05]}}"), None, plots=False).summary
        out[c] = s
    return out


def test_every_compliance_grasps_on_the_needle(grasps):
    for c, s in grasps.items():
        assert s["grasp_z"] is not None, (c, s["outcome"], s["outcome_reason"], s["outcome_detail"])


def test_the_grasp_moves_monotonically_from_the_intention_to_z_star(grasps):
    z_i = np.array(resolve_scenario("exp3").operator.intended_grasp)
    z_star = np.array(grasps[1.0]["optimizer"]["z_star"])
    d = z_star - z_i
    assert np.linalg.norm(d) > 0.5  # the intention and z* far apart: the test can tell
    along = [float((np.array(grasps[c]["grasp_z"]) - z_i) @ d / (d @ d)) for c in COMPLIANCES]
    off = [float(np.linalg.norm(np.array(grasps[c]["grasp_z"]) - z_i - a * d)) for c, a in zip(COMPLIANCES, along)]
    assert np.all(np.diff(along) > 0.1), along  # each quarter of compliance moves the grasp on
    assert abs(along[0]) < 0.05 and abs(along[-1] - 1.0) < 0.05, along  # from z_i to z*
    np.testing.assert_allclose(along, COMPLIANCES, atol=0.06)  # to the fraction c of the way
    assert max(off) < 0.05, off  # along the segment on the manifold
