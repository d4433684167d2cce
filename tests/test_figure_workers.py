"""The figures drawn by the run's figure processes are the figures drawn in the run's own process,
byte for byte; a worker that dies or fails costs no figure; no worker outlives its run."""

import multiprocessing
import os

import pytest

from drake_suture.results.figure_workers import SHARES, FigureWorkers
from drake_suture.results.plots import FIGURE_NAMES, write_figures
from drake_suture.run import run_scenario
from drake_suture.scenario import LoadScenario


@pytest.fixture(scope="module")
def run():
    scenario = LoadScenario(scenario_name="exp1")
    return scenario, run_scenario(scenario, None, plots=False)


@pytest.fixture(scope="module")
def reference(run, tmp_path_factory):
    scenario, result = run
    folder = tmp_path_factory.mktemp("in_process")
    paths = write_figures(result.summary, result.logs, scenario, folder)
    return {p.name: p.read_bytes() for p in paths}


def test_shares_cover_every_figure_once():
    names = [name for share in SHARES for name in share]
    assert sorted(names) == sorted(FIGURE_NAMES)


def _draw(workers, run, folder):
    scenario, result = run
    workers.submit(result.summary, result.logs, scenario, folder)
    return workers.collect()


def test_workers_draw_the_same_figures(run, reference, tmp_path):
    workers = FigureWorkers.start()
    if (os.cpu_count() or 1) >= 2:
        assert len(workers._workers) == len(SHARES)  # forked, each importing matplotlib now
    processes = [p for p, _, _ in workers._workers]
    paths = _draw(workers, run, tmp_path)
    assert [p.name for p in paths] == [n for n in FIGURE_NAMES if n in reference]
    for p in paths:
        assert p.read_bytes() == reference[p.name], p.name
    assert not any(p.is_alive() for p in processes)  # ended with the collect
    assert workers._workers == []


def test_a_dead_worker_costs_no_figure(run, reference, tmp_path):
    workers = FigureWorkers.start()
    for process, _, _ in workers._workers:
        process.kill()
        process.join()
    paths = _draw(workers, run, tmp_path)
    assert sorted(p.name for p in paths) == sorted(reference)
    for p in paths:
        assert p.read_bytes() == reference[p.name], p.name


def test_a_worker_that_fails_costs_no_figure(run, reference, tmp_path, monkeypatch):
    # the workers are forked after the patch: they fail to draw, and the run's process draws instead
    import drake_suture.results.figure_workers as module

    def broken(*args, **kwargs):
        raise RuntimeError("a worker's draw failed")

    monkeypatch.setattr(module, "write_figures", broken)
    workers = FigureWorkers.start()
    monkeypatch.setattr(module, "write_figures", write_figures)  # the run's process draws as usual
    paths = _draw(workers, run, tmp_path)
    assert sorted(p.name for p in paths) == sorted(reference)


def test_a_closed_run_leaves_no_worker():
    workers = FigureWorkers.start()
    processes = [p for p, _, _ in workers._workers]
    workers.close()
    assert not any(p.is_alive() for p in processes)
    assert not [c for c in multiprocessing.active_children() if c.name.startswith("figures:")]
