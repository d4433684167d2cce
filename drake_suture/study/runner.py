"""Running a study: the paired runs as Ray tasks, resumable, into ``runs.csv``, ``stats.json`` and figures.

Resumable and lossless: a re-run of the same command skips the runs already in
``runs.csv`` (keyed by operator, guidance and seed) and computes only what is missing;
a killed study loses at most the runs in flight. A run that raises, or whose worker
dies, is a row with ``outcome = error`` and the error in ``error``; the study goes on.
Such rows count as done (the error is the run's result); ``retry_errors`` runs them
again. stats.json and the figures cover operators ``0 .. N − 1``: a study resumed with a
smaller N keeps the table's other rows but leaves them out.

Failure injection, for the tests (``tests/test_study.py``): the environment variable
:data:`INJECT_FAILURE_ENV` of the *driver*, a comma-separated list of
``OPERATOR:guided|unguided[:raise|exit]`` (e.g. ``1:unguided,0:guided:exit``), marks
those runs' task specs so that, inside the worker, the run raises ``RuntimeError`` at
its start (``raise``, the default) or the worker process dies (``exit``: ``os._exit``).
A worker's death is recorded as ``WorkerCrashedError`` (Ray's full message goes to
stderr: it holds process ids, and the table is kept the same from run to run).
"""

from __future__ import annotations

import dataclasses
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_suture.results.files import dumps
from drake_suture.study.operators import OperatorDistribution, operator_scenario, resolve_scenario
from drake_suture.study.stats import compute_stats
from drake_suture.study.table import COLUMNS, RunTable, atomic_write, error_fields, result_fields

INJECT_FAILURE_ENV = "DRAKE_SUTURE_STUDY_INJECT_FAILURE"


def run_one(spec: dict) -> dict:
    """One run of a study (what a Ray task executes): the result fields of its summary, or
    of its error. Never raises for a failed run: the error is the result."""
    from drake_suture.run import run_scenario

    t = time.perf_counter()
    try:
        if spec.get("inject_failure") == "exit":
            os._exit(3)
        if spec.get("inject_failure"):
            raise RuntimeError(f"injected failure in the worker (test hook {INJECT_FAILURE_ENV})")
        summary = run_scenario(spec["scenario"], None, plots=False, dataset=spec.get("dataset")).summary
        return result_fields(summary)
    except Exception as err:  # the run's error is its result; the study goes on
        return error_fields(err, time.perf_counter() - t)


def check_address(address: str, timeout: float = 2.0) -> None:
    """Raises ValueError unless ``address`` (``host:port``, ``ray://host:port``) accepts a TCP
    connection within ``timeout`` seconds (``auto`` is left to Ray)."""
    if address == "auto":
        return
    text = address.split("://", 1)[-1]
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"--address must be HOST:PORT (e.g. 10.0.0.5:6379) or ray://HOST:PORT; got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as err:
        raise ValueError(f"--address {address}: cannot reach a Ray cluster there ({err.strerror or err}); "
                         "start one with `ray start --head` or omit --address to run locally") from err


@dataclass
class StudyResult:
    out: Path
    stats: dict
    rows: list = field(repr=False)
    computed: int = 0
    figures: list = field(default_factory=list)


def _check_out(out) -> Path:
    text = os.fspath(out) if out is not None else ""
    if not str(text).strip():
        raise ValueError("--out must name a folder; got an empty path")
    path = Path(text).expanduser().absolute()
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out {text!r} is a file, not a folder")
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"--out {text!r}: {str(probe)!r} is not a writable folder")
    return path


def _injected_failures() -> set:
    text = os.environ.get(INJECT_FAILURE_ENV, "").strip()
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        index, arm, *kind = item.split(":")
        kind = kind[0] if kind else "raise"
        if not index.isdigit() or arm not in ("guided", "unguided") or kind not in ("raise", "exit"):
            raise ValueError(f"{INJECT_FAILURE_ENV} must be OPERATOR:guided|unguided[:raise|exit] items; got {item!r}")
        out[(int(index), arm == "guided")] = kind
    return out


def run_study(name: str, operators: int, out, seed: int = 0, workers: int | None = None,
              address: str | None = None, override: str | None = None, scenario_file=None, progress: bool = True,
              retry_errors: bool = False, figures: bool = True,
              distribution: OperatorDistribution | str | None = None, dataset=None) -> StudyResult:
    """Runs (or resumes) a study; see :mod:`drake_suture.study` and the module docstring.

    Args:
      name: the scenario (see :func:`resolve_scenario`).
      operators: how many operators (N >= 1); each runs guided and unguided.
      out: the study folder (created; a folder holding another study is refused).
      seed: the study's seed (integer >= 0).
      workers: local Ray worker processes (default: all cores); ignored with ``address``.
      address: an existing Ray cluster (``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``).
      override: YAML overrides of the base scenario (the sampled fields replace theirs).
      scenario_file: the scenarios file ``name`` is in (default: the shipped one).
      progress: show a tqdm progress bar (stderr).
      retry_errors: run again the runs recorded with ``outcome = error``.
      figures: write the figures.
      distribution: the operators' :class:`OperatorDistribution` (default: the documented
        one), or YAML overrides of its fields (``'grasp_n: [0, 0.3]'``).
      dataset: a folder to write each computed run's logs into as an MCAP file,
        ``operator<i>_<guided|unguided>.mcap`` (:mod:`drake_suture.results.dataset`).
    Raises:
      ValueError: bad input, before anything is started or written.
    """
    if isinstance(operators, bool) or not isinstance(operators, (int, np.integer)) or operators <= 0:
        raise ValueError(f"--operators must be an integer >= 1; got {operators!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"--seed must be an integer >= 0; got {seed!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers <= 0):
        raise ValueError(f"--workers must be an integer >= 1; got {workers!r}")
    if distribution is None or isinstance(distribution, str):
        distribution = OperatorDistribution().with_overrides(distribution)
    else:
        distribution.validate()
    base = resolve_scenario(name, override, scenario_file)
    if dataset is not None:
        from drake_suture.results.dataset import check_path

        dataset = check_path(Path(dataset) / "operator000_guided.mcap", "--dataset").parent.absolute()
        if dataset.exists() and not dataset.is_dir():
            raise ValueError(f"--dataset {str(dataset)!r} is a file; a study writes a folder of .mcap files")
    failures = _injected_failures()
    if address:
        check_address(address)
    folder = _check_out(out)
    identity = {"scenario": name, "scenario_file": None if scenario_file is None else str(Path(scenario_file).absolute()),
                "seed": int(seed), "override": override or None,
                "distribution": dataclasses.asdict(distribution), "columns": list(COLUMNS)}
    meta = folder / "study.json"
    if meta.exists():
        import json

        try:
            previous = json.loads(meta.read_text())
        except ValueError as err:
            raise ValueError(f"{meta} is not readable JSON ({err}); choose another --out") from err
        if previous != json.loads(dumps(identity)):
            raise ValueError(f"--out {str(out)!r} holds another study (scenario {previous.get('scenario')!r}, seed "
                             f"{previous.get('seed')!r}, its overrides or distribution differ); choose another --out")
    elif folder.exists() and (folder / "runs.csv").exists():
        raise ValueError(f"--out {str(out)!r} holds a runs.csv without its study.json; choose another --out")

    folder.mkdir(parents=True, exist_ok=True)
    lock = _lock(folder)
    try:
        if not meta.exists():
            atomic_write(meta, dumps(identity) + "\n")
        table = RunTable(folder / "runs.csv")
        params = [distribution.sample(seed, i) for i in range(int(operators))]
        if retry_errors:
            table.drop({(r["operator"], r["guidance"], r["seed"]) for r in table.rows if r["outcome"] == "error"})
        done = table.keys()
        specs = []
        for i, p in enumerate(params):
            for guidance in (False, True):
                if (i, guidance, p["seed"]) in done:
                    continue
                specs.append({"operator": i, "guidance": guidance, "params": p,
                              "scenario": operator_scenario(base, p, guidance, distribution.tremor_bandwidth),
                              "inject_failure": failures.get((i, guidance)),
                              "dataset": None if dataset is None else str(
                                  dataset / f"operator{i:03d}_{'guided' if guidance else 'unguided'}.mcap")})
        computed = 0
        try:  # the input was checked above: a ValueError from here on is a failure, not bad input (exit 1)
            if specs:
                computed = _execute(specs, table, workers, address, progress, name)
            table.sort()
            stats = compute_stats(table.rows, int(operators))
            stats = {"scenario": name, "seed": int(seed), "override": override or None,
                     "distribution": dataclasses.asdict(distribution), **stats}
            atomic_write(folder / "stats.json", dumps(stats) + "\n")
            written = []
            if figures:
                from drake_suture.study.plots import write_study_figures

                written = write_study_figures([r for r in table.rows if r["operator"] < operators],
                                              base.resolved_scene(), folder, num_samples=base.num_samples,
                                              lam=base.lam, limits=base.joint_limits(), name=name)
        except ValueError as err:
            raise RuntimeError(f"the study stopped after its input was checked: {err} (runs.csv keeps the "
                               "finished runs; run the same command again to resume)") from err
        return StudyResult(out=folder, stats=stats, rows=table.rows, computed=computed, figures=written)
    finally:
        lock.close()


def _lock(folder: Path):
    import fcntl

    f = open(folder / ".study.lock", "w")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise ValueError(f"another study is writing {folder} right now")
    return f


def _execute(specs: list[dict], table: RunTable, workers, address, progress: bool, name: str) -> int:
    """Runs ``specs`` as Ray tasks, appending each finished run to ``table``; returns how many."""
    import signal

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage reports: nothing leaves localhost
    import ray
    from tqdm import tqdm

    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    common = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR", configure_logging=True)
    if address:
        ray.init(address=address, **{k: v for k, v in common.items() if k != "include_dashboard"})
    else:
        # address="local": always a private instance, even when a cluster runs on this machine
        ray.init(address="local", num_cpus=int(workers or os.cpu_count() or 1), _node_ip_address="127.0.0.1",
                 **common)
    # SIGINT/SIGTERM are deferred to between waits and then handed to the handlers that were
    # there before (the CLI's: exit 130/143). Raised inside Ray's blocking calls they would
    # come out as a plain KeyboardInterrupt; Ray also installs handlers of its own.
    received = []
    for s in handlers:
        signal.signal(s, lambda signum, frame: received.append(signum))
    task = ray.remote(num_cpus=1, max_retries=0)(run_one)
    pending = {}
    count = 0
    errors = 0
    bar = tqdm(total=len(specs), desc=f"study {name}", unit="run", disable=not progress, dynamic_ncols=True,
               file=sys.stderr, mininterval=0.5)
    try:
        for spec in specs:
            pending[task.remote({key: spec[key] for key in ("scenario", "inject_failure", "dataset")})] = spec
        while pending:
            if received:
                _deliver(received[0], handlers)
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)  # short: signals get handled
            for ref in ready:
                spec = pending.pop(ref)
                try:
                    fields = ray.get(ref)
                except ray.exceptions.RayError as err:  # the worker died, or Ray lost the task
                    fields = error_fields(f"{type(err).__name__}: the worker process died or Ray lost the task "
                                           "(Ray's message on stderr)", None)
                    bar.write(f"operator {spec['operator']} {'guided' if spec['guidance'] else 'unguided'}: "
                              f"{type(err).__name__}: {' '.join(str(err).split())[:400]}", file=sys.stderr)
                row = {"operator": spec["operator"], "guidance": spec["guidance"], **spec["params"], **fields}
                table.append(row)
                count += 1
                errors += row["outcome"] == "error"
                bar.update(1)
                if errors:
                    bar.set_postfix(errors=errors)
    except KeyboardInterrupt:
        bar.close()
        print(f"drake-suture study: stopped with {len(table.rows)} runs in {table.path} ({len(pending)} in flight "
              "lost); run the same command to resume", file=sys.stderr)
        raise
    finally:
        bar.close()
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # already finished or gone
                pass
        ray.shutdown()
        for s, h in handlers.items():
            signal.signal(s, h)
    return count


def _deliver(signum: int, handlers: dict) -> None:
    """Calls the handler that was in place for ``signum`` before the study (it raises)."""
    import signal

    handler = handlers.get(signum)
    if callable(handler):
        handler(signum, None)
    if handler == signal.SIG_IGN:
        return
    raise KeyboardInterrupt() if signum == signal.SIGINT else SystemExit(128 + signum)


__all__ = ["INJECT_FAILURE_ENV", "StudyResult", "check_address", "run_one", "run_study"]
