"""The Python API refuses what it cannot take with an error naming the argument and what it takes."""

import pytest

from drake_suture.diagram import MakeSutureDiagram
from drake_suture.scenario import LoadScenario
from drake_suture.station import MakeDvrkStation


@pytest.mark.parametrize("call, error, words", [
    (lambda: MakeDvrkStation(None), TypeError, "scenario must be a drake_suture.scenario.SutureScenario"),
    (lambda: MakeDvrkStation("exp3"), TypeError, "LoadScenario(scenario_name='exp3')); got str"),
    (lambda: MakeSutureDiagram(None), TypeError, "scenario must be a drake_suture.scenario.SutureScenario"),
    (lambda: LoadScenario(scenario_name="exp3", scenario_text=42), TypeError,
     "scenario_text must be YAML overrides (str) or None; got int"),
    (lambda: LoadScenario(filename=123), TypeError,
     "filename must be the path of a scenarios file (str or os.PathLike) or None; got int"),
    (lambda: LoadScenario(scenario_name=3), TypeError, "scenario_name must be a scenario's name (str) or None"),
])
def test_api_misuse_names_the_argument(call, error, words):
    with pytest.raises(error) as info:
        call()
    assert words in str(info.value)


@pytest.mark.parametrize("factory", [MakeDvrkStation, MakeSutureDiagram])
def test_a_mutated_scenario_is_refused_naming_the_field(factory):
    """The factories validate what they are given, not only what LoadScenario returned."""
    s = LoadScenario(scenario_name="exp3")
    s.plant_time_step = -1.0
    with pytest.raises(ValueError, match=r"plant_time_step must lie in \[0.0001, 0.002\] s; got -1"):
        factory(s)
