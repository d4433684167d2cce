"""A run's scenario: the scene (:mod:`.scene`), the run's fields and their bounds
(:mod:`.config`), the YAML checks (:mod:`.fields`), and :func:`LoadScenario`."""

from drake_suture.scenario.config import (FIELD_UNITS, MAX_SIMULATED_TIME, SCENARIOS_FILE, STITCH_TIMINGS,
                                          LoadScenario, OperatorConfig, SutureScenario, TrackerConfig, WrenchLimits,
                                          config_fields, fields_table, load_scenario, needle_rest_pose,
                                          scenario_names)
from drake_suture.scenario.scene import Scene, StitchPoints

__all__ = ["FIELD_UNITS", "MAX_SIMULATED_TIME", "SCENARIOS_FILE", "STITCH_TIMINGS", "LoadScenario", "OperatorConfig",
           "SutureScenario", "TrackerConfig", "WrenchLimits", "config_fields", "fields_table", "load_scenario",
           "needle_rest_pose", "scenario_names", "Scene", "StitchPoints"]
