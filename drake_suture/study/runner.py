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
:data:`SIGNAL_AT_START_ENV` (``SIGTERM`` or ``SIGINT``) makes the driver send itself that
signal while Ray starts, the moment a signal is hardest to honour.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_suture.results.files import dumps
from drake_suture.scenario.randomize import feasible_fraction
from drake_suture.study.operators import OperatorDistribution, operator_scenario, resolve_scenario
from drake_suture.study.stats import compute_stats
from drake_suture.study.table import COLUMNS, RunTable, atomic_write, error_fields, result_fields

INJECT_FAILURE_ENV = "DRAKE_SUTURE_STUDY_INJECT_FAILURE"
#: The test hook that sends this process a signal (``SIGTERM``, ``SIGINT``) as Ray starts.
SIGNAL_AT_START_ENV = "DRAKE_SUTURE_STUDY_SIGNAL_AT_START"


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
        scenario = spec["scenario"]
        summary = run_scenario(scenario, None, plots=False, dataset=spec.get("dataset")).summary
        fields = result_fields(summary)
        fields["feasible_fraction"] = feasible_fraction(scenario.resolved_scene(), scenario.num_samples, scenario.lam,
                                                        scenario.joint_limits())
        return fields
    except Exception as err:  # the run's error is its result; the study goes on
        return error_fields(err, time.perf_counter() - t)


#: The first bytes a gRPC client sends (HTTP/2's connection preface, then an empty SETTINGS
#: frame); a gRPC server (Ray's GCS, the Ray Client server) answers with a SETTINGS frame.
_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])


def check_address(address: str, timeout: float = 2.0) -> None:
    """Raises ValueError unless ``address`` (``host:port``, ``ray://host:port``) accepts a TCP
    connection and answers as a gRPC server (Ray's GCS and its client server are) within
    ``timeout`` seconds each (``auto`` is left to Ray). Anything else there — a web server, a
    port that accepts and never answers — is refused in bounded time, before a study starts."""
    if address == "auto":
        return
    text = address.split("://", 1)[-1]
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"--address must be HOST:PORT (e.g. 10.0.0.5:6379) or ray://HOST:PORT; got {address!r}")
    hint = "start one with `ray start --head` or omit --address to run locally"
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout) as conn:
            conn.settimeout(timeout)
            try:
                conn.sendall(_HTTP2_PREFACE)
                header = conn.recv(9)
            except socket.timeout:
                raise ValueError(f"--address {address}: no answer within {timeout:g} s: not a Ray cluster; "
                                 f"{hint}") from None
            except OSError:
                header = b""
    except OSError as err:
        raise ValueError(f"--address {address}: cannot reach a Ray cluster there ({err.strerror or err}); "
                         f"{hint}") from err
    if len(header) < 4 or header[3] != 4:  # the frame's type byte: 4 is SETTINGS
        raise ValueError(f"--address {address}: the server there does not speak Ray's protocol (gRPC): not a "
                         f"Ray cluster; {hint}")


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
    distribution.check_scenario(base)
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

    created = [p for p in (folder, meta, folder / "runs.csv", folder / ".study.lock") if not p.exists()]
    folder.mkdir(parents=True, exist_ok=True)
    lock = _lock(folder)
    computed, table = 0, None
    try:
        if not meta.exists():
            atomic_write(meta, dumps(identity) + "\n")
        table = RunTable(folder / "runs.csv")
        if retry_errors:
            table.drop({(r["operator"], r["guidance"], r["seed"]) for r in table.rows if r["outcome"] == "error"})
        done = table.keys()
        specs = _specs(base, distribution, int(seed), int(operators), done, failures, dataset)
        todo = 2 * int(operators) - sum(1 for key in done if key[0] < operators)
        try:  # the input was checked above: a ValueError from here on is a failure, not bad input (exit 1)
            first = next(specs, None)
            if first is not None:
                computed = _execute(itertools.chain([first], specs), todo, table, workers, address, progress, name)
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
    except BaseException as err:  # interrupted (or failed) with no run finished: the folder as it was
        finished = getattr(err, "runs_finished", 0) or computed or (table is not None and table.rows)
        if isinstance(err, (KeyboardInterrupt, SystemExit)) and not finished and not retry_errors:
            lock.close()
            for path in reversed(created):
                if path.is_file():
                    path.unlink()
                elif path.is_dir() and not any(path.iterdir()):
                    path.rmdir()
            err.out_dir = out
        raise
    finally:
        lock.close()


def _specs(base, distribution: OperatorDistribution, seed: int, operators: int, done: set, failures: dict,
           dataset: Path | None = None):
    """The task specs of the runs not in ``done``, operator by operator: each operator is drawn
    (and its scenarios built) only when its runs are about to be submitted, so a study of any
    size starts its first runs at once and holds only the runs in flight."""
    for i in range(operators):
        p = distribution.sample(seed, i)
        for guidance in (False, True):
            if (i, guidance, p["seed"]) in done:
                continue
            yield {"operator": i, "guidance": guidance, "params": p,
                   "scenario": operator_scenario(base, p, guidance, distribution.tremor_bandwidth),
                   "inject_failure": failures.get((i, guidance)),
                   "dataset": None if dataset is None else str(
                       dataset / f"operator{i:03d}_{'guided' if guidance else 'unguided'}.mcap")}


def _lock(folder: Path):
    import fcntl

    f = open(folder / ".study.lock", "w")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise ValueError(f"another study is writing {folder} right now")
    return f


def _execute(specs, total: int, table: RunTable, workers, address, progress: bool, name: str) -> int:
    """Runs ``specs`` (an iterator) as Ray tasks, a few per CPU in flight, appending each finished
    run to ``table``; returns how many. ``total``: how many runs ``specs`` holds, for the bar.

    SIGINT/SIGTERM are held from before Ray starts, then handed — once Ray has started, and
    between waits — to the handlers that were there before (the CLI's, which raise: exit
    130/143); Ray is shut down on the way out.
    Ray starts in a thread of its own (:class:`_RayThread`), so that it installs no SIGTERM
    handler of its own (``ray.init`` does so only on the main thread) and a signal while it
    starts is held until it has started, then stops it: no Ray process is left behind
    whenever the signal comes. A run's interrupt carries ``runs_finished`` (how many of this
    call's runs reached the table)."""
    import signal

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage reports: nothing leaves localhost
    ray = _import_ray()
    from tqdm import tqdm

    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    received = []

    def hold(signum, frame):
        received.append(signum)

    for s in handlers:
        signal.signal(s, hold)
    pending = {}
    cpus = 1
    count = 0
    errors = 0
    bar = None
    owner = _RayThread(workers, address)
    try:
        owner.start()
        for s in handlers:  # again: a Ray imported before installs a handler of its own in ray.init
            signal.signal(s, hold)
        if received:
            _deliver(received[0], handlers)
        task = ray.remote(num_cpus=1, max_retries=0)(run_one)
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        window = 2 * cpus + 2  # (submitted ahead: a run starts as soon as a worker frees; one CPU each)
        bar = tqdm(total=total, desc=f"study {name}", unit="run", disable=not progress, dynamic_ncols=True,
                   file=sys.stderr, mininterval=0.5)
        while True:
            for spec in itertools.islice(specs, max(0, window - len(pending))):
                pending[task.remote({key: spec[key] for key in ("scenario", "inject_failure", "dataset")})] = spec
            if not pending:
                break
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
    except (KeyboardInterrupt, SystemExit) as err:
        if bar is not None:
            bar.close()
        if count or table.rows:
            running = min(len(pending), cpus)  # each run takes one CPU: the rest were queued, not started
            print(f"drake-suture study: stopped with {len(table.rows)} runs in {table.path} ({running} running "
                  f"lost, {len(pending) - running} queued not started); run the same command to resume",
                  file=sys.stderr)
        err.runs_finished = count
        raise
    finally:
        if bar is not None:
            bar.close()
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # already finished or gone
                pass
        owner.stop()
        for s, h in handlers.items():
            signal.signal(s, h)
    return count


#: Ray's switch for the C++ failure signal handler its core worker installs (read when ``ray``
#: is imported): in the driver that handler takes SIGTERM from Python's, reports it as a crash
#: and can abort the driver after the study stopped (exit -6 instead of 143).
_NO_FAILURE_HANDLER_ENV = "RAY_DISABLE_FAILURE_SIGNAL_HANDLER"


def _import_ray():
    """``ray``, imported with :data:`_NO_FAILURE_HANDLER_ENV` set for this process only (the
    processes Ray starts keep their crash reports)."""
    if "ray" in sys.modules or _NO_FAILURE_HANDLER_ENV in os.environ:
        import ray

        return ray
    os.environ[_NO_FAILURE_HANDLER_ENV] = "1"
    try:
        import ray
    finally:
        del os.environ[_NO_FAILURE_HANDLER_ENV]
    return ray


#: How long Ray may take to start (or to connect to ``--address``) [s]; beyond it the study fails.
RAY_START_TIMEOUT = 120.0


class _StartTimeout(RuntimeError):
    """Ray did not start within :data:`RAY_START_TIMEOUT` (its thread still runs ``ray.init``)."""


class _RayThread:
    """The thread that starts Ray and, at the end, stops it (see :func:`_execute`): it lives as
    long as Ray does, because the processes ``ray.init`` starts die with the thread that
    started them (Ray sets their parent-death signal). The test hook :data:`SIGNAL_AT_START_ENV`
    sends the named signal to this process as Ray starts."""

    def __init__(self, workers, address):
        import threading

        common = dict(log_to_driver=False, logging_level="ERROR", configure_logging=True)
        if address:
            self._kwargs = dict(address=address, **common)
        else:
            # address="local": always a private instance, even when a cluster runs on this machine
            self._kwargs = dict(address="local", num_cpus=int(workers or os.cpu_count() or 1),
                                _node_ip_address="127.0.0.1", include_dashboard=False, **common)
        self._what = f"connect to {address}" if address else "start"
        self._started, self._stop = threading.Event(), threading.Event()
        self._error = None
        self._thread = threading.Thread(target=self._run, name="ray", daemon=True)

    def _run(self) -> None:
        import ray

        try:
            ray.init(**self._kwargs)
        except BaseException as err:  # handed to the main thread
            self._error = err
            ray.shutdown()
            return
        finally:
            self._started.set()
        self._stop.wait()
        ray.shutdown()

    def start(self) -> None:
        """Starts Ray and waits for it, at most :data:`RAY_START_TIMEOUT`; raises what ``ray.init`` raised."""
        import logging
        import signal

        quiet = _Quiet()  # ray.init notes that it set no SIGTERM handler off the main thread: the intent
        logging.getLogger("ray._private.worker").addFilter(quiet)
        hook = os.environ.get(SIGNAL_AT_START_ENV, "").strip()
        try:
            self._thread.start()
            if hook:
                os.kill(os.getpid(), getattr(signal, hook))
            self._started.wait(RAY_START_TIMEOUT)
        finally:
            logging.getLogger("ray._private.worker").removeFilter(quiet)
        if not self._started.is_set():
            raise _StartTimeout(f"Ray did not {self._what} within {RAY_START_TIMEOUT:g} s")
        if self._error is not None:
            raise self._error

    def stop(self) -> None:
        """Stops Ray (when it started) and waits for its thread, at most :data:`RAY_START_TIMEOUT`."""
        self._stop.set()  # (also when its start timed out: the thread shuts Ray down if it comes up later)
        if self._thread.is_alive():
            self._thread.join(RAY_START_TIMEOUT)


class _Quiet:
    """A logging filter that drops Ray's note about the SIGTERM handler it did not set."""

    @staticmethod
    def filter(record) -> bool:
        return "SIGTERM handler is not set" not in record.getMessage()


def _deliver(signum: int, handlers: dict) -> None:
    """Calls the handler that was in place for ``signum`` before the study (it raises)."""
    import signal

    handler = handlers.get(signum)
    if callable(handler):
        handler(signum, None)
    if handler == signal.SIG_IGN:
        return
    raise KeyboardInterrupt() if signum == signal.SIGINT else SystemExit(128 + signum)


__all__ = ["INJECT_FAILURE_ENV", "RAY_START_TIMEOUT", "SIGNAL_AT_START_ENV", "StudyResult", "check_address", "run_one", "run_study"]
