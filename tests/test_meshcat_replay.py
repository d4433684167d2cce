"""`drake-suture run --meshcat`: the live view carries the arms and the needle, and the run saves a replay."""

from pydrake.geometry import StartMeshcat

from drake_suture.run import run_scenario
from drake_suture.scenario import LoadScenario


def test_meshcat_run_shows_the_models_and_writes_a_replay(tmp_path):
    meshcat = StartMeshcat()
    result = run_scenario(LoadScenario(scenario_name="exp1"), tmp_path, meshcat=meshcat, plots=False)
    assert result.summary["outcome"] == "joint_limit"  # experiment 1's point
    for model in ("psm", "mtm", "needle"):
        assert meshcat.HasPath(f"/drake/visualizer/{model}"), model
    # the replay: the viewer (what an empty Meshcat saves) plus the scene and the
    # recorded animation of the whole run (~240 kB more for experiment 1)
    html = (tmp_path / "meshcat.html").read_text()
    empty = len(StartMeshcat().StaticHtml())
    assert "<html" in html[:1000]
    assert len(html) > empty + 100_000
