"""The simulated user study (drake_suture.study): the real entry point in subprocesses, on Ray.

One small study (experiment 3, 2 operators, 2 workers, a 2.5 s reach timeout; through
the documented test hook one run raises inside its worker and another kills its
worker) is the reference;
the other tests resume it, kill and restart a copy, and feed bad input.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from drake_suture import study
from drake_suture.study import runner
from drake_suture.kinematics.needle import ALPHA_MAX, ALPHA_MIN

ARGS = ["study", "exp3", "--operators", "2", "--workers", "2", "--seed", "3", "--override", "reach_timeout: 2.5"]
ENV = {**os.environ, study.INJECT_FAILURE_ENV: "1:unguided,0:guided:exit", "MPLBACKEND": "Agg"}


#: Where the studies' drivers start: outside the source tree, since Ray puts the driver's working
#: folder on its workers' path and the tree's copy of the package has no compiled numba cache.
OUTSIDE = tempfile.gettempdir()


def _cli(args, env=ENV, **kwargs):
    kwargs.setdefault("cwd", OUTSIDE)
    return subprocess.run([sys.executable, "-m", "drake_suture.cli", *args], env=env, capture_output=True,
                          text=True, timeout=180, **kwargs)


def _strict(text: str):
    def bad(name):
        raise ValueError(f"non-finite {name} in JSON")

    return json.loads(text, parse_constant=bad)


def _rows(path: Path) -> list[dict]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


def _without_timings(path: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in study.TIMING_COLUMNS} for r in _rows(path)]


def _copy_study(out: Path, copy: Path) -> Path:
    """A copy of a finished study's files (its folder's files, not its subfolders)."""
    copy.mkdir()
    for f in out.iterdir():
        if f.is_file():
            (copy / f.name).write_bytes(f.read_bytes())
    return copy


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "ref"
    result = _cli([*ARGS, "--out", str(out)])
    assert result.returncode == 0, result.stderr
    return out, result


def test_table_stats_and_figures(reference):
    out, result = reference
    rows = _rows(out / "runs.csv")
    assert tuple(rows[0]) == study.COLUMNS
    assert sorted((int(r["operator"]), r["guidance"]) for r in rows) == [
        (0, "false"), (0, "true"), (1, "false"), (1, "true")]
    for i in (0, 1):  # a paired design: the same operator and seed with and without guidance
        pair = [r for r in rows if r["operator"] == str(i)]
        assert {k: v for k, v in pair[0].items() if k in study.PARAMETERS + ("seed",)} == \
               {k: v for k, v in pair[1].items() if k in study.PARAMETERS + ("seed",)}
    stats = _strict((out / "stats.json").read_text())
    assert stats["runs"] == 4 and stats["pairs"] == 2 and stats["errors"] == 2
    for name in study.PRIMARY:
        for arm in ("guided", "unguided"):
            s = stats["primary"][name][arm]
            assert s["runs"] == 2 and 0.0 <= s["ci95"][0] <= s["ci95"][1] <= 1.0
    assert set(stats["secondary"]) == set(study.SECONDARY)
    assert stats["endpoints"]["primary"] == study.PRIMARY  # declared in the file itself
    assert stats["scenes"]["drawn"] == 2 and 0.0 <= stats["scenes"]["feasible_fraction_median"] <= 1.0
    for name in ("study_paired.png", "study_grasps.png", "study_compliance.png"):
        assert (out / name).stat().st_size > 10_000
    assert "4 runs computed" in result.stdout


def test_a_run_that_raises_or_kills_its_worker_is_a_row_with_its_error(reference):
    out, result = reference
    rows = {(r["operator"], r["guidance"]): r for r in _rows(out / "runs.csv")}
    raised, crashed = rows[("1", "false")], rows[("0", "true")]
    assert raised["outcome"] == crashed["outcome"] == "error"
    assert "RuntimeError: injected failure in the worker" in raised["error"]
    assert crashed["error"].startswith("WorkerCrashedError")
    assert "WorkerCrashedError" in result.stderr  # Ray's own message, for the user
    others = [r for k, r in rows.items() if k not in (("1", "false"), ("0", "true"))]
    assert len(others) == 2 and all(r["outcome"] != "error" and not r["error"] for r in others)


def test_a_second_identical_invocation_recomputes_nothing(reference, tmp_path, monkeypatch):
    out, _ = reference
    copy = _copy_study(out, tmp_path / "again")
    before = (copy / "runs.csv").read_bytes()
    monkeypatch.setattr(runner, "_execute", lambda *a, **k: pytest.fail("Ray was started for nothing"))
    from drake_suture.cli import main

    assert main([*ARGS, "--out", str(copy)]) == 0
    assert (copy / "runs.csv").read_bytes() == before
    assert _strict((copy / "stats.json").read_text()) == _strict((out / "stats.json").read_text())


def test_a_failure_after_the_input_was_checked_is_exit_1_not_bad_input(reference, tmp_path, monkeypatch, capsys):
    """A ValueError raised once the runs are under way (here by the statistics) is a failure (exit 1,
    "failed"), not the one-line bad-input error (exit 2); the finished runs stay in runs.csv."""
    out, _ = reference
    copy = _copy_study(out, tmp_path / "again")
    before = (copy / "runs.csv").read_bytes()

    def broken(rows, operators):
        raise ValueError("a bug in the statistics")

    monkeypatch.setattr(runner, "compute_stats", broken)
    from drake_suture.cli import main

    assert main([*ARGS, "--out", str(copy)]) == 1
    err = capsys.readouterr().err
    assert "failed: RuntimeError" in err and "a bug in the statistics" in err and "error:" not in err, err
    assert (copy / "runs.csv").read_bytes() == before


def test_killed_mid_way_and_restarted_gives_the_same_table(reference, tmp_path):
    """SIGTERM after the first row, then the same command again: the table of an
    uninterrupted study (timings aside) — which also checks same seed → same table."""
    out, _ = reference
    target = tmp_path / "killed"
    args = [*ARGS, "--out", str(target), "--no-figures"]
    proc = subprocess.Popen([sys.executable, "-m", "drake_suture.cli", *args], env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=OUTSIDE)
    table = target / "runs.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if table.exists() and len(_rows(table)) >= 1:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    partial = _rows(table)
    assert 1 <= len(partial) < 4
    assert "resume" in stderr
    # the runs in flight counted as they are: at most one per worker running, the rest queued
    lost = re.search(r"\((\d+) running lost, (\d+) queued not started\)", stderr)
    assert lost and 1 <= int(lost[1]) <= 2 and int(lost[1]) + int(lost[2]) == 4 - len(partial), stderr
    result = _cli(args)
    assert result.returncode == 0, result.stderr
    assert f"{4 - len(partial)} runs computed" in result.stdout
    assert _without_timings(table) == _without_timings(out / "runs.csv")


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("args, words", [
    (["study", "exp3", "--operators", "0"], "--operators must be an integer >= 1"),
    (["study", "exp3", "--operators", "-2"], "--operators must be an integer >= 1"),
    (["study", "exp9", "--operators", "2"], "unknown scenario 'exp9'"),
    (["study", "exp3", "--operators", "2", "--address", "PORT"], "cannot reach a Ray cluster"),
    (["study", "exp3", "--operators", "2", "--distribution", "grasp_preference: [2, 0]"],
     "distribution.grasp_preference must be [n, alpha] on the manifold"),
    (["study", "exp3", "--operators", "2", "--distribution", "rcm_position: [0.01, -0.01]"],
     "distribution.rcm_position must be [low, high] with -0.1 <= low <= high <= 0.1 m"),
    (["study", "exp3", "--operators", "2", "--distribution", "hand_position_error: -1"],
     "distribution.hand_position_error must be a number in [0, 0.005] m"),
    (["study", "exp3", "--operators", "2", "--distribution", "grasp: 1"], "unknown field 'grasp'"),
    # each range is checked against what an operator's scenario accepts, at both ends
    (["study", "exp3", "--operators", "2", "--distribution", "tracker_latency_frames: [0, 100]"],
     "--distribution tracker_latency_frames [0, 100]: its high end gives an invalid scenario: tracker.latency"),
    (["study", "exp3", "--operators", "2", "--distribution", "reaction_delay: [20, 30]"],
     "--distribution reaction_delay [20, 30]: its low end gives an invalid scenario: operator.start_time"),
    # a number YAML reads as text is a number, as in --override
    (["study", "exp3", "--operators", "2", "--distribution", "stiffness_translational: [200, 1.0e9]"],
     "--distribution stiffness_translational [200, 1e+09]: its high end gives an invalid scenario: "
     "operator.stiffness"),
    (["study", "exp3", "--operators", "2", "--distribution", "{compliance: [0, 0.4], compliance: [0.6, 1.0]}"],
     "--distribution: duplicate key 'compliance'"),
])
def test_bad_input_is_one_line_exit_2_nothing_started(args, words, tmp_path, monkeypatch):
    args = [a.replace("PORT", f"127.0.0.1:{_closed_port()}") for a in args]
    result = _cli([*args, "--out", str(tmp_path / "s")])
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], result.stderr
    assert not (tmp_path / "s").exists()
    # The same command in this process with Ray refused: the input is checked before Ray starts.
    import types

    from drake_suture import cli

    def no_ray(*a, **k):
        raise AssertionError("Ray was started before the input was checked")

    monkeypatch.setitem(sys.modules, "ray", types.SimpleNamespace(init=no_ray, is_initialized=lambda: False,
                                                                  remote=no_ray, get=no_ray, wait=no_ray))
    assert cli.main([*args, "--out", str(tmp_path / "s")]) == 2
    assert not (tmp_path / "s").exists()


def test_a_distribution_number_yaml_reads_as_text_is_a_number():
    d = study.OperatorDistribution().with_overrides("stiffness_translational: [2.0e2, 4.0e2]")
    assert d.stiffness_translational == (200.0, 400.0)
    with pytest.raises(ValueError, match="distribution.compliance must be"):
        study.OperatorDistribution().with_overrides("compliance: [0, abc]")
    assert study.OperatorDistribution().with_overrides("stitch_yaw_deg: [-1.0e0, 1]").scene.stitch_yaw_deg == (-1.0, 1)


class _Server:
    """A loopback TCP server that is not Ray: ``http`` answers HTTP/1 (a web server), ``silent``
    accepts connections and never answers (a black hole)."""

    def __init__(self, kind: str):
        import threading

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self.kind, self.conns = kind, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            if self.kind == "http":
                try:
                    conn.recv(1024)
                    conn.sendall(b"HTTP/1.0 400 Bad request\r\nContent-Length: 0\r\n\r\n")
                except OSError:
                    pass

    def close(self):
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.mark.parametrize("kind, words", [("http", "does not speak Ray's protocol"), ("silent", "no answer within")])
def test_an_address_that_is_not_ray_is_refused_in_bounded_time_nothing_written(kind, words, tmp_path):
    server = _Server(kind)
    try:
        result = _cli(["study", "exp3", "--operators", "1", "--address", f"127.0.0.1:{server.port}",
                       "--out", str(tmp_path / "s")])  # (_cli bounds it: a hang fails the test)
    finally:
        server.close()
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"drake-suture: error: --address 127.0.0.1:{server.port}") \
        and words in lines[0], result.stderr
    assert not (tmp_path / "s").exists()


def _processes_in(folder: Path) -> list[int]:
    """The live (not zombie) processes whose working folder is ``folder``: Ray's processes start
    in the driver's, whatever their command line and environment become (``ray::IDLE``
    overwrites both)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if os.readlink(entry / "cwd") == str(folder) and \
                    (entry / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
                found.append(int(entry.name))
        except OSError:  # gone, or not ours
            continue
    return found


@pytest.mark.parametrize("existing", [False, True])
def test_sigterm_while_ray_starts_is_143_no_ray_left_and_the_folder_as_before(existing, tmp_path):
    """SIGTERM sent while ``ray.init`` runs (the documented hook sends it right after Ray's start
    began): exit 143, the interrupted line, no Ray process left, ``--out`` as it was."""
    out = tmp_path / "s"
    if existing:
        out.mkdir()
        (out / "notes.txt").write_text("mine\n")
    cwd = tmp_path / "cwd"  # the driver's own working folder: Ray's processes are those in it
    cwd.mkdir()
    env = {**os.environ, runner.SIGNAL_AT_START_ENV: "SIGTERM", "MPLBACKEND": "Agg"}
    result = _cli(["study", "exp3", "--operators", "1", "--workers", "1", "--no-figures", "--out", str(out)], env=env,
                  cwd=cwd)
    assert result.returncode == 143, result.stderr
    lines = result.stderr.strip().splitlines()
    assert lines == [f"drake-suture: interrupted (SIGTERM); nothing written: {out} keeps its previous contents"], \
        result.stderr
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"] if existing else not out.exists()
    deadline = time.monotonic() + 30  # ray.shutdown has stopped them; the kernel may lag in reaping
    while _processes_in(cwd) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _processes_in(cwd) == []


def test_a_huge_study_starts_its_runs_at_once(tmp_path):
    """A billion operators: the runs start without drawing them all first (drawn as submitted);
    SIGTERM once the first run is in the table stops it as any study (143, resumable)."""
    out = tmp_path / "huge"
    proc = subprocess.Popen([sys.executable, "-m", "drake_suture.cli", "study", "exp3", "--operators", "1000000000",
                             "--workers", "1", "--no-figures", "--no-progress", "--override", "reach_timeout: 1.0",
                             "--out", str(out)], env={**os.environ, "MPLBACKEND": "Agg"},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=OUTSIDE)
    table = out / "runs.csv"
    try:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and proc.poll() is None:
            if table.exists() and len(_rows(table)) >= 1:
                break
            time.sleep(0.1)
        assert proc.poll() is None and table.exists() and len(_rows(table)) >= 1, "no run finished"
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            _, stderr = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:  # (never leave the driver and its Ray behind)
            proc.kill()
            _, stderr = proc.communicate()
            raise
    assert proc.returncode == 143, stderr
    assert "run the same command to resume" in stderr
    assert re.search(r"\(1 running lost, \d+ queued not started\)", stderr), stderr  # one worker: one running


def test_an_interrupt_after_the_runs_finished_keeps_them(tmp_path, monkeypatch):
    """A signal while the statistics or figures are made, after runs finished: runs.csv keeps
    them (the study resumes from it), not the folder as it was."""
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "compute_stats", interrupted)
    out = tmp_path / "s"
    with pytest.raises(KeyboardInterrupt):
        study.run_study("exp3", 1, out, seed=2, workers=1, progress=False, figures=False,
                        override="reach_timeout: 0.5")
    assert len(_rows(out / "runs.csv")) == 2 and (out / "study.json").exists()


def test_a_folder_of_another_study_is_refused(reference, tmp_path):
    out, _ = reference
    with pytest.raises(ValueError, match="holds another study"):
        study.run_study("exp3", 2, out, seed=4, override="reach_timeout: 2.5")


def test_operators_are_sampled_within_the_documented_bounds_and_independently_of_n():
    d = study.OperatorDistribution()
    draws = [d.sample(7, i) for i in range(50)]
    assert d.sample(7, 3) == draws[3]  # operator i does not depend on how many are drawn
    assert d.sample(8, 3) != draws[3]
    for p in draws:
        assert 0.0 <= p["intended_n"] <= 1.0 and ALPHA_MIN <= p["intended_alpha"] <= ALPHA_MAX
        assert 0.0 <= p["compliance"] <= 1.0 and 0.1 <= p["reaction_delay_s"] <= 0.5
        assert p["tracker_latency_frames"] in (0, 1, 2)
    # by eye: around the preference [0.15, 0], truncated to the manifold
    n = np.array([p["intended_n"] for p in draws])
    assert 0.08 < np.median(n) < 0.22 and np.mean(n <= 0.3) > 0.75
    fixed = d.with_overrides("grasp_scatter: [0, 0]\nhand_position_error: 0\nhand_rotation_error: 0")
    assert all((fixed.sample(7, i)["intended_n"], fixed.sample(7, i)["intended_alpha"]) == (0.15, 0.0)
               for i in range(5))
    assert all(fixed.sample(7, i)[k] == 0.0 for i in range(5) for k in study.operators.DRAWN[2:])
    assert fixed.sample(7, 3)["seed"] == draws[3]["seed"]
    hand = np.array([[p[k] for k in study.operators.DRAWN[2:5]] for p in draws])
    assert 0.2e-3 < hand.std() < 1.0e-3  # 0.5 mm per axis
    base = study.resolve_scenario("exp3")
    s = study.operator_scenario(base, draws[0], guidance=False)
    assert not s.guidance and s.operator.seed == s.tracker.seed == draws[0]["seed"]
    assert s.tracker.latency == pytest.approx(draws[0]["tracker_latency_frames"] * s.tracker.period)
    assert base.guidance  # the base scenario is not modified


def test_statistics_against_hand_values():
    assert study.wilson_interval(0, 0) is None
    lo, hi = study.wilson_interval(8, 10)  # textbook: 0.490 - 0.943
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert study.rank_biserial([1.0, 2.0, 3.0]) == 1.0
    assert study.rank_biserial([-1.0, 2.0, 0.0]) == pytest.approx((2 - 1) / 3)
    cmp = study.paired_comparison([2.0, 3.0, 4.0, 5.0, 6.0, 7.0], [1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    assert cmp["p_value"] == pytest.approx(2 / 2**6)  # exact two-sided: all six differences positive
    assert cmp["rank_biserial"]["value"] == 1.0 and cmp["median_difference"]["value"] == 3.5
    lo, hi = cmp["median_difference"]["ci95"]
    assert 1.0 <= lo <= 3.5 <= hi <= 6.0  # a bootstrap median of the differences 1..6
    assert study.paired_comparison([1.0], [1.0])["p_value"] is None
    assert math.isfinite(study.paired_comparison([1.0, 2.0], [0.0, 0.0])["p_value"])
    # degenerate comparisons: reported as such, no p-value
    assert "every value is 2" in study.paired_comparison([2.0] * 4, [2.0] * 4)["degenerate"]
    at = study.paired_comparison([0.1, 0.2, 0.3], [1e-7, 3e-7, 0.0], bound=0.0)
    assert at["p_value"] is None and "every unguided value sits at the bound 0" in at["degenerate"]
    assert at["at_bound"] == {"guided": 0, "unguided": 3}
    # Holm: sorted p (0.01, 0.02, 0.04) x (3, 2, 1), running max; an untested one stays out
    assert study.holm({"a": 0.04, "b": 0.01, "c": 0.02, "d": None}) == pytest.approx(
        {"a": 0.04, "b": 0.03, "c": 0.04, "d": None})
    assert study.holm({"a": 0.5, "b": 0.4}) == {"a": 0.8, "b": 0.8}


def test_compute_stats_pairs_runs_by_operator():
    def row(i, guided, outcome, margin):
        r = {c: None for c in study.COLUMNS}
        r.update(operator=i, guidance=guided, seed=i, compliance=0.5, outcome=outcome, min_joint_margin=margin,
                 grasp_time_s=1.0 if margin is not None else None)
        return r

    rows = [row(0, True, "completed", 0.2), row(0, False, "joint_limit", 0.0),
            row(1, True, "completed", 0.1), row(1, False, "completed", 0.05),
            row(2, True, "no_grasp", None), row(2, False, "error", None), row(3, True, "completed", 0.3)]
    s = study.compute_stats(rows, 3)  # operator 3 is beyond N: left out
    assert s["runs"] == 6 and s["pairs"] == 3 and s["errors"] == 1
    c = s["primary"]["completed"]
    assert c["guided"]["successes"] == 2 and c["unguided"]["successes"] == 1
    assert c["guided_only"] == 1 and c["unguided_only"] == 0 and c["p_value"] == 1.0
    assert c["risk_difference"]["value"] == pytest.approx(1 / 3)
    m = s["secondary"]["min_joint_margin"]
    assert m["pairs"] == 2 and m["median_guided"] == pytest.approx(0.15) and m["rank_biserial"]["value"] == 1.0
    assert m["missing"] == {"guided_only": 0, "unguided_only": 0, "both": 1}  # operator 2: counted, not dropped
    assert m["at_bound"] == {"guided": 0, "unguided": 1}
    assert s["guided_only"]["peak_guidance_force_n"]["runs"] == 0


def test_the_report_block_renders_the_endpoints_and_replaces_only_its_block():
    from drake_suture.study.report import BEGIN, END, markdown, replace_block

    def row(i, guided, outcome, margin, joints=None):
        r = {c: None for c in study.COLUMNS}
        r.update(operator=i, guidance=guided, seed=i, compliance=0.5, outcome=outcome, min_joint_margin=margin,
                 grasp_time_s=1.0, stitch_progress_final=1.0, saturated_joints=joints, feasible_fraction=0.1)
        return r

    rows = [row(0, True, "completed", 0.2), row(0, False, "joint_limit", 0.0, "4"),
            row(1, True, "path_lost", 0.1), row(1, False, "completed", 0.05)]
    s = {"scenario": "exp3", "seed": 0, **study.compute_stats(rows, 2)}
    assert s["primary"]["stitch_within_limits"]["guided"]["successes"] == 2  # path_lost is within the limits
    assert s["primary"]["stitch_within_limits"]["unguided"]["successes"] == 1  # joint 4 at its limit is not
    text = markdown(s, "python sims/study_report.py --operators 2")
    assert "| primary: stitch within the joint limits | 2/2 " in text and "| primary: `completed` | 1/2 " in text
    assert "McNemar 1 vs 0" in text and "outcomes, unguided: 1 completed, 1 joint_limit" in text
    doc = f"# t\nbefore\n{BEGIN}\nOLD-BLOCK\n{END}\nafter\n"
    new = replace_block(doc, text)
    assert new.startswith("# t\nbefore\n") and new.endswith(f"{END}\nafter\n") and "OLD-BLOCK" not in new
    with pytest.raises(ValueError, match="has no"):
        replace_block("no markers", text)
