"""A simulated user study: paired guided / unguided runs over many sampled operators, on Ray.

``drake-suture study NAME --operators N [--seed S] [--workers K] [--address ADDR] --out DIR``
(Python: :func:`run_study`). From the seed it samples N simulated operators from the
documented :class:`OperatorDistribution` (the grasp each chooses by eye around the surgeon's
preference, its hand's positioning error, compliance and yield time, hand impedance, tremor,
reaction delay, tracker noise and latency) and a scene for each
(:mod:`drake_suture.scenario.randomize`: the needle's pose, the stitch, the PSM's placement).
Each operator runs twice — with and without the guidance — with the same seed and scene (a
paired design); each run is one closed-loop simulation of the scenario (no figures), one Ray task.

Results in DIR:

- ``runs.csv``: one row per run (:data:`COLUMNS`), appended as each run finishes
  (:mod:`~drake_suture.study.table`);
- ``stats.json`` (strict JSON; :mod:`~drake_suture.study.stats`): the endpoints declared up
  front (primary: the stitch within the joint limits, ``completed``; secondary: margins, joint
  speed, TOV, tip error, time to grasp, grasped), intention to treat over every pair, exact
  McNemar and Wilcoxon tests Holm-corrected per family, effect sizes with 95 % bootstrap
  intervals, degenerate comparisons named instead of tested, the guidance force for the guided
  arm alone;
- figures (:mod:`~drake_suture.study.plots`): ``study_paired.png``,
  ``study_grasps.png``, ``study_compliance.png``;
- ``study.json``: what the study is (scenario, seed, overrides, distribution), so
  that a resumed study cannot mix runs of another one.

The parts: :mod:`~drake_suture.study.operators` (the population and its sampling),
:mod:`~drake_suture.study.runner` (the Ray tasks, resuming, the files).
"""

from drake_suture.study.operators import OperatorDistribution, operator_scenario, resolve_scenario
from drake_suture.study.runner import INJECT_FAILURE_ENV, StudyResult, check_address, run_one, run_study
from drake_suture.study import operators
from drake_suture.study.stats import (METRICS, PRIMARY, SECONDARY, compute_stats, holm, paired_comparison, rank_biserial,
                                      wilson_interval)
from drake_suture.study.table import COLUMNS, PARAMETERS, RESULTS, TIMING_COLUMNS, RunTable, result_fields

__all__ = ["COLUMNS", "INJECT_FAILURE_ENV", "METRICS", "PRIMARY", "SECONDARY", "holm", "operators", "PARAMETERS", "RESULTS", "TIMING_COLUMNS",
           "OperatorDistribution", "RunTable", "StudyResult", "check_address", "compute_stats", "operator_scenario",
           "paired_comparison", "rank_biserial", "resolve_scenario", "result_fields", "run_one", "run_study",
           "wilson_interval"]
