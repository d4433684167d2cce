"""A bridge session: the scenario run at real time with its arms on CRTK over ROS 2.

``--mtm crtk``: a real MTM (or a Touch through its CRTK driver) drives the simulated MTM's twin
and feels the guidance (:class:`~drake_suture.bridge.mtm.CrtkMtm`). ``--psm-server``: the
simulated PSM obeys its CRTK clients and publishes its measurements
(:class:`~drake_suture.bridge.psm_server.PsmServer`); its command is then theirs alone (the
task's follower and stitch executor run, their command unused), and the jaws close on the
clients' ``jaw/servo_jp`` (its angle is the task diagram's ``mtm.gripper``). ``--mtm sim`` with ``--psm-server``: the simulated MTM stands
idle (nobody's hand on it) while the clients drive the PSM.

The build, the monitor and the summary are :mod:`drake_suture.run`'s (as teleop's are), paced
by the simulator at real time; a line every second reports the simulated time, the real-time
rate over the last second and the link. The session ends at the run's end, or on Ctrl-C
(SIGINT) or SIGTERM with the same summary, figures and verdict of what was simulated; the
summary gains a ``bridge`` section.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.framework import EventStatus

#: ``--mtm`` choices.
MTM_SOURCES = ("crtk", "sim")


@dataclass
class Bridge:
    """A bridge session's settings (the CLI's options)."""

    mtm: str = "crtk"
    psm_server: bool = False
    arm_names: tuple = ("MTMR", "PSM1")
    domain_id: int = 0
    record: Path | None = None      # the received messages (JSON Lines), with their simulated arrival times
    realtime_rate: float = 1.0      # the simulator's target rate
    report_period: float = 1.0      # [s] simulated, between the rate lines
    out_stream: object = field(default=sys.stdout, repr=False)

    def check(self) -> "Bridge":
        """Raises ValueError naming the first bad setting; returns self."""
        from drake_suture.bridge.transport import check_domain_id

        if self.mtm not in MTM_SOURCES:
            raise ValueError(f"--mtm must be one of {', '.join(MTM_SOURCES)}; got {self.mtm!r}")
        if self.mtm == "sim" and not self.psm_server:
            raise ValueError("--mtm sim serves nothing without --psm-server (the simulated MTM and PSM then only "
                             "talk to each other: that is `drake-suture run`)")
        names = tuple(self.arm_names)
        if len(names) != 2 or not all(isinstance(n, str) and n.isidentifier() for n in names):
            raise ValueError(f"--arm-names must be two names of letters, digits and _ (e.g. MTMR PSM1); got {names}")
        check_domain_id(self.domain_id)
        if not (np.isfinite(self.realtime_rate) and self.realtime_rate > 0):
            raise ValueError(f"the real-time rate must be > 0; got {self.realtime_rate}")
        return self


def run_bridge(scenario, out, bridge: Bridge, plots: bool = True):
    """Runs a bridge session of ``scenario`` (see the module docstring) and writes ``summary.json``
    and the figures into ``out`` (an :class:`~drake_suture.results.files.OutputFolder`, or None),
    the received messages into ``bridge.record``. Returns the :class:`~drake_suture.run.RunResult`;
    its summary has a ``bridge`` section."""
    from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

    from drake_suture import run as run_module
    from drake_suture.bridge.transport import Node, require

    require()
    bridge.check()
    scenario.validate()
    scenario, state, optimizer_start = run_module.prepare(scenario)
    say = bridge.out_stream
    mtm_name, psm_name = bridge.arm_names
    node = Node(bridge.domain_id)
    record: list = []
    refusals: list = []
    holder = {}
    g = scenario.guidance_period

    def log(line: str) -> None:
        refusals.append(line)
        print(f"bridge: {line}", file=say, flush=True)

    links = []  # the CRTK MTM link, told to release the arm when the session ends
    ended = {"by": None, "t": None}

    def connect(builder, suture):
        from drake_suture.bridge.mtm import CrtkMtm
        from drake_suture.diagram import MTM_GRIPPER, OPERATOR_PRESENT
        from drake_suture.bridge.psm_server import PsmServer

        loggers = {}
        if bridge.mtm == "crtk":
            mtm = builder.AddSystem(CrtkMtm(node, mtm_name, period=g, record=record))
            links.append(mtm)
            builder.Connect(suture.GetOutputPort("mtm_handle_pose"), mtm.GetInputPort("handle_pose"))
            builder.Connect(suture.GetOutputPort("mtm_handle_velocity"), mtm.GetInputPort("handle_velocity"))
            builder.Connect(suture.GetOutputPort("rendered_wrench"), mtm.GetInputPort("rendered_wrench"))
            builder.Connect(mtm.GetOutputPort("handle_wrench"), suture.GetInputPort("mtm.handle_wrench"))
            builder.Connect(mtm.GetOutputPort("operator_present"), suture.GetInputPort(OPERATOR_PRESENT))
            if not bridge.psm_server:
                builder.Connect(mtm.GetOutputPort("gripper"), suture.GetInputPort(MTM_GRIPPER))
            for name in ("link", "published_wrench"):
                loggers[name] = LogVectorOutput(mtm.GetOutputPort(name), builder, publish_period=g)
        else:  # the simulated MTM, idle: no hand on its handle
            idle = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
            builder.Connect(idle.get_output_port(), suture.GetInputPort("mtm.handle_wrench"))
        if bridge.psm_server:
            server = builder.AddSystem(PsmServer(node, limits=scenario.joint_limits(), arm=psm_name,
                                                 period=scenario.teleop_period, record=record, log=log))
            builder.Connect(suture.GetOutputPort("psm_state"), server.GetInputPort("psm_state"))
            builder.Connect(suture.GetOutputPort("psm_net_actuation"), server.GetInputPort("psm_effort"))
            builder.Connect(server.GetOutputPort("psm_command"), suture.GetInputPort("psm.servo_jp"))
            builder.Connect(server.GetOutputPort("jaw"), suture.GetInputPort(MTM_GRIPPER))
            loggers["server"] = LogVectorOutput(server.GetOutputPort("server"), builder, publish_period=g)
        holder["loggers"] = loggers

    try:
        b = run_module.build(scenario, None, operator=None, connect=connect, record=False,
                             psm_command="input" if bridge.psm_server else "task")
        simulator = run_module.make_simulator(b, bridge.realtime_rate)
        ended.update(by=None, t=None)
        rate = _RateReport(bridge, say)
        wrench_wall: list = []

        def tick(root_context):
            t = root_context.get_time()
            wrench_wall.append(time.perf_counter())
            rate.maybe_report(t, root_context)
            return None

        simulator.set_monitor(run_module.make_monitor(b, state, tick))
        print(f"bridge: domain {bridge.domain_id}, CYCLONEDDS_URI {os.environ.get('CYCLONEDDS_URI')}; "
              + (f"{mtm_name} over CRTK" if bridge.mtm == "crtk" else "the simulated MTM idle")
              + (f"; serving {psm_name}" if bridge.psm_server else "") + "; running at real time (Ctrl-C ends)",
              file=say, flush=True)
        wall = time.perf_counter()
        try:
            run_module.advance(b, simulator, state)
            ended.update(by="aborted" if state.aborted else "done", t=float(b.context.get_time()))
        except KeyboardInterrupt as err:  # Ctrl-C or SIGTERM: the session ends there, its files written
            ended.update(by="interrupted", t=float(getattr(err, "sim_time", None) or b.context.get_time()))
        wall = time.perf_counter() - wall
        result = run_module.summarize(b, state, wall)
    finally:
        for link in links:  # a zero wrench before the node goes: the real arm renders nothing after
            link.release(float(ended.get("t") or 0.0))
        node.close()
        if bridge.record is not None:
            _write_record(bridge.record, record)
    result.summary["optimizer"]["start"] = optimizer_start
    s = result.summary
    logs = {name: (lg.FindLog(b.context).sample_times().copy(), lg.FindLog(b.context).data().T.copy())
            for name, lg in holder["loggers"].items()}
    result.logs.update({f"bridge_{name}": log for name, log in logs.items()})
    s["bridge"] = _summary(bridge, scenario, logs, record, refusals, ended, wrench_wall, rate)
    rtf = s.get("real_time_factor")
    if rtf is not None and rtf < 0.95 * bridge.realtime_rate:
        s["bridge"]["warning"] = (f"the machine did not keep real time: {rtf:.2f}x on average (target 1x); the "
                                  "arms' messages came that much slower than their simulated rates")
    if ended["by"] == "interrupted":
        s["events"].append({"t": ended["t"], "event": "interrupted"})
        s["outcome_detail"] = f"the session was interrupted at t = {ended['t']:.3f} s; " + s["outcome_detail"]
    if out is not None:
        run_module.write_outputs(result, scenario, out.path, None, plots)
        out.commit()
    return result


class _RateReport:
    """The line every ``report_period`` of simulated time: the rate of the last period and the link."""

    def __init__(self, bridge: Bridge, say):
        self._period, self._say = bridge.report_period, say
        self._last = None
        self.rates: list = []

    def maybe_report(self, t: float, root_context) -> None:
        now = time.perf_counter()
        if self._last is None:
            self._last = (t, now)
            return
        t0, w0 = self._last
        if t - t0 < self._period - 1e-9:
            return
        rate = (t - t0) / max(now - w0, 1e-9)
        self.rates.append(rate)
        self._last = (t, now)
        print(f"bridge: t = {t:7.3f} s  {rate:4.2f}x real time", file=self._say, flush=True)


def _spans(times: np.ndarray, flag: np.ndarray) -> list:
    """The ``[start, end]`` spans of ``times`` where ``flag`` holds."""
    spans, start = [], None
    for t, f in zip(times, flag):
        if f and start is None:
            start = float(t)
        elif not f and start is not None:
            spans.append([start, float(t)])
            start = None
    if start is not None:
        spans.append([start, float(times[-1])])
    return spans


def _summary(bridge, scenario, logs, record, refusals, ended, wrench_wall, rate) -> dict:
    from drake_suture.bridge.mtm import STALE_AFTER, topics as mtm_topics
    from drake_suture.bridge.psm_server import PUBLISH_PERIOD, topics as psm_topics

    mtm_name, psm_name = bridge.arm_names
    received = {}
    for entry in record:
        received[entry["topic"]] = received.get(entry["topic"], 0) + 1
    s = {"mtm": bridge.mtm, "psm_server": bridge.psm_server, "arm_names": [mtm_name, psm_name],
         "domain_id": bridge.domain_id, "cyclonedds_uri": os.environ.get("CYCLONEDDS_URI"),
         "ended_by": ended["by"], "ended_at_s": ended["t"], "received": received,
         "target_realtime_rate": bridge.realtime_rate,
         "min_realtime_rate_per_report": min(rate.rates) if rate.rates else None}
    if "link" in logs:
        times, link = logs["link"]
        _, w = logs["published_wrench"]
        wall = np.diff(wrench_wall) if len(wrench_wall) > 1 else np.array([])
        s["mtm_link"] = {
            "topics": mtm_topics(mtm_name), "stale_after_s": STALE_AFTER,
            "wrench_messages": int(len(times)), "wrench_rate_hz_stamps": (float((len(times) - 1) / (times[-1] - times[0]))
                                                                         if len(times) > 1 else None),
            "wrench_rate_hz_wall": float(1.0 / np.mean(wall)) if len(wall) else None,
            "max_published_force_n": float(np.max(np.linalg.norm(w[:, :3], axis=1))) if len(w) else 0.0,
            "max_published_torque_nm": float(np.max(np.linalg.norm(w[:, 3:], axis=1))) if len(w) else 0.0,
            "absent_spans": _spans(times, link[:, 2] < 0.5),
            "stale_spans": _spans(times, (link[:, 2] > 0.5) & (link[:, 0] < 0.5)),
            "limits": {"force_n": scenario.wrench_limits.max_force, "torque_nm": scenario.wrench_limits.max_torque}}
    if "server" in logs:
        _, server = logs["server"]
        s["psm_server"] = {"topics": psm_topics(psm_name), "publish_period_s": PUBLISH_PERIOD,
                           "commands_accepted": int(server[-1, 1]) if len(server) else 0,
                           "commands_refused": int(server[-1, 2]) if len(server) else 0, "refusals": refusals}
    return s


def _write_record(path: Path, record: list) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text("".join(json.dumps(entry) + "\n" for entry in record))
    os.replace(tmp, path)


__all__ = ["Bridge", "MTM_SOURCES", "run_bridge"]
