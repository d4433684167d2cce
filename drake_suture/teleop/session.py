"""A teleoperation session: the scenario run at real time with the person's hand on the MTM.

The diagram is ``MakeSutureDiagram(scenario, meshcat, operator=None)``: a
:class:`~drake_suture.systems.teleop_hand.TeleopHand` drives its ``mtm.handle_wrench``,
``guidance_enable``, ``console.operator_present`` and ``mtm.gripper`` inputs from the session's events (a script, or the
page's keys and gamepad: :mod:`drake_suture.teleop.events`); the page shows
:class:`~drake_suture.teleop.view.PageView`, served with its status line, legend and rumble by
:class:`~drake_suture.teleop.page.PageServer`; the build, the monitor and the summary are
:mod:`drake_suture.run`'s, and the summary gains a ``teleop`` section.

A live session starts when the page is ready and the person says so: the page says "press
Enter to start" once Meshcat's key map has reached it, and the simulation's clock starts at
that key (Meshcat's key binding, so the keys work from the first tick). The verdict goes to
the page at the end and stays there.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.framework import EventStatus

from drake_suture.diagram import MTM_GRIPPER, OPERATOR_PRESENT
from drake_suture.systems.mapping import forward_map_twist
from drake_suture.systems.teleop_hand import KEYS, LEASH, MAX_HAND_FORCE, MAX_HAND_TORQUE, SPEEDS, TeleopHand, key_label
from drake_suture.teleop.events import MeshcatInput, ScriptInput, dump_events
from drake_suture.teleop.view import PageView

@dataclass
class Session:
    """A teleoperation session's settings (the CLI's options)."""

    headless: bool = False
    events: list | None = None      # an input script: replay it (the page's keys are then ignored)
    record: Path | None = None
    wait_timeout: float | None = None  # [s] for the browser (None: forever)
    close_grace: float = 1.0        # [s] wall time without a page before a live run ends
    realtime_rate: float = 1.0      # the simulator's target rate (0: as fast as it goes; tests)
    host: str = "localhost"         # where the page is served (Meshcat listens there too)
    out_stream: object = field(default=sys.stdout, repr=False)


def _write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def run_teleop(scenario, out, session: Session, meshcat=None, plots: bool = True, dataset=None):
    """Runs a teleoperation session of ``scenario`` (see the module docstring) and writes
    ``summary.json``, the figures and ``inputs.yaml`` (the applied events) into ``out`` (an
    :class:`~drake_suture.results.files.OutputFolder`), and the events into ``session.record``;
    with ``dataset`` (a ``.mcap`` path) the session's logs, the hand's included, as ROS 2
    messages (:mod:`drake_suture.results.dataset`).
    Returns the :class:`~drake_suture.run.RunResult`; its summary has a ``teleop`` section."""
    from pydrake.geometry import Meshcat

    from drake_suture import run as run_module
    from drake_suture.systems.mapping import calibrate

    scenario.validate()
    scenario, state, optimizer_start = run_module.prepare(scenario)  # as run: the reachability check, z0
    if meshcat is None:
        meshcat = Meshcat()
    scene = scenario.resolved_scene()
    mapping, _ = calibrate(scene, scenario.operator.intended_grasp, scenario.reach_start_offset)
    source = ScriptInput(session.events) if session.events is not None else None
    live = MeshcatInput(meshcat)  # the key map is shown in the page in either case
    PageView.add_controls(meshcat)
    active = source if source is not None else live
    record: list = []
    holder = {}

    def connect(builder, suture):
        hand = builder.AddSystem(TeleopHand(
            active, mapping.R_c, mapping.scale, scenario.operator.stiffness, scenario.operator.damping,
            period=scenario.guidance_period, guidance=scenario.guidance, record=record))
        builder.Connect(suture.GetOutputPort("mtm_handle_pose"), hand.GetInputPort("handle_pose"))
        builder.Connect(suture.GetOutputPort("mtm_handle_velocity"), hand.GetInputPort("handle_velocity"))
        builder.Connect(hand.GetOutputPort("handle_wrench"), suture.GetInputPort("mtm.handle_wrench"))
        builder.Connect(hand.GetOutputPort("guidance_enable"), suture.GetInputPort("guidance_enable"))
        for output, name in (("operator_present", OPERATOR_PRESENT), ("gripper", MTM_GRIPPER)):
            builder.Connect(hand.GetOutputPort(output), suture.GetInputPort(name))
        from pydrake.systems.primitives import LogVectorOutput

        g = scenario.guidance_period
        holder["hand"] = hand
        holder["loggers"] = {
            "target_velocity": LogVectorOutput(hand.GetOutputPort("target_velocity"), builder, publish_period=g),
            "target_lead": LogVectorOutput(hand.GetOutputPort("target_lead"), builder, publish_period=g),
            "handle_velocity": LogVectorOutput(suture.GetOutputPort("mtm_handle_velocity"), builder,
                                               publish_period=g)}

    b = run_module.build(scenario, meshcat, operator=None, connect=connect, record=False, poses=dataset is not None)
    page = None
    if not session.headless:
        from drake_suture.teleop.page import PageServer

        m_port = meshcat.port()  # the page on the next free port after Meshcat's (wrapping round in Meshcat's range)
        page = PageServer(m_port, session.host, [*range(m_port + 1, 7100), *range(7000, m_port)])
    say = session.out_stream
    try:
        hand = holder["hand"]
        hand_context = hand.GetMyContextFromRoot(b.context)
        view = PageView(meshcat, b, hand, scene.radius, mapping, page)
        view.frame_camera()
        if b.visualizer is not None:  # the arms and the needle on the page before the clock starts
            b.visualizer.ForcedPublish(b.visualizer.GetMyContextFromRoot(b.context))
        view.update(0.0)
        url = page.url() if page is not None else meshcat.web_url()
        print(f"teleop: the page at {url} (Meshcat at {meshcat.web_url()})", file=say, flush=True)
        print("teleop: keys " + "; ".join(f"{c} {key_label(c)}" for c in KEYS), file=say, flush=True)
        if page is not None:
            _wait_for_start(meshcat, live, view, session, url, say)

        p_start = b.suture.GetOutputPort("mtm_handle_pose").Eval(b.suture.GetMyContextFromRoot(b.context)).translation().copy()
        simulator = run_module.make_simulator(b, session.realtime_rate)
        ended = {"by": None, "t": None}
        ticks = [0]
        page_gone = [None]
        closed = [None]  # when the page was found closed (simulated time)

        def tick(root_context):
            t = root_context.get_time()
            if hand.quit_requested(hand_context):
                ended.update(by="page_closed" if closed[0] is not None else "quit", t=t)
                return EventStatus.ReachedTermination(hand, "quit")
            ticks[0] += 1
            if ticks[0] % 7 == 0:  # 35 ms: the page at ~30 Hz
                view.update(t)
                if not session.headless:
                    if meshcat.GetNumActiveConnections() == 0:
                        now = time.perf_counter()
                        page_gone[0] = page_gone[0] or now
                        if now - page_gone[0] > session.close_grace and closed[0] is None:
                            closed[0] = t
                            active.request_quit()  # through the input path: a recording ends here too
                    else:
                        page_gone[0] = None
            return None

        simulator.set_monitor(run_module.make_monitor(b, state, tick))
        try:
            wall = run_module.advance(b, simulator, state, stop=lambda: ended["by"] is not None)
        finally:
            if session.record is not None:
                _write_text_atomic(session.record, dump_events(record))
        if ended["by"] is None:
            ended.update(by="aborted" if state.aborted else "done", t=float(b.context.get_time()))
        result = run_module.summarize(b, state, wall)
        result.summary["optimizer"]["start"] = optimizer_start
        s = result.summary
        logs = {name: (lg.FindLog(b.context).sample_times().copy(), lg.FindLog(b.context).data().T.copy())
                for name, lg in holder["loggers"].items()}
        v_target = logs["target_velocity"][1]
        v_handle = logs["handle_velocity"][1]
        applied = result.logs["applied_wrench"][1]
        rendered = result.logs["rendered_wrench"][1]
        rtf = s.get("real_time_factor")
        s["teleop"] = {
            "ended_by": ended["by"], "ended_at_s": ended["t"], "input": "script" if source is not None else "page",
            "input_events": len(record), "target_realtime_rate": session.realtime_rate,
            "kept_real_time": bool(rtf is not None and rtf >= 0.95 * session.realtime_rate),
            "min_windowed_realtime_rate": view.min_rate,
            "max_target_speed_m_s": float(np.max(np.linalg.norm(v_target[:, :3], axis=1))) if len(v_target) else 0.0,
            "max_target_angular_speed_rad_s": float(np.max(np.linalg.norm(v_target[:, 3:], axis=1))) if len(v_target) else 0.0,
            "max_target_lead_m": float(np.max(logs["target_lead"][1][:, 0])) if len(v_target) else 0.0,
            "max_target_lead_rad": float(np.max(logs["target_lead"][1][:, 1])) if len(v_target) else 0.0,
            "max_handle_speed_m_s": float(np.max(np.linalg.norm(v_handle[:, :3], axis=1))) if len(v_handle) else 0.0,
            "max_hand_force_n": float(np.max(np.linalg.norm(applied[:, :3], axis=1))) if len(applied) else 0.0,
            "max_hand_torque_nm": float(np.max(np.linalg.norm(applied[:, 3:], axis=1))) if len(applied) else 0.0,
            "max_rendered_force_n": float(np.max(np.linalg.norm(rendered[:, :3], axis=1))) if len(rendered) else 0.0,
            "max_rendered_torque_nm": float(np.max(np.linalg.norm(rendered[:, 3:], axis=1))) if len(rendered) else 0.0,
            "handle_position_final": b.suture.GetOutputPort("mtm_handle_pose").Eval(
                b.suture.GetMyContextFromRoot(b.context)).translation().tolist(),
            "handle_position_start": p_start.tolist(),
            "handle_displacement_key_axes_m": None,
            "limits": {"target_speed_m_s": SPEEDS["fast"][0] / mapping.scale, "target_angular_speed_rad_s": SPEEDS["fast"][1],
                       "hand_force_n": MAX_HAND_FORCE, "hand_torque_nm": MAX_HAND_TORQUE,
                       "target_lead_m": LEASH[0], "target_lead_rad": LEASH[1],
                       "rendered_force_n": scenario.wrench_limits.max_force,
                       "rendered_torque_nm": scenario.wrench_limits.max_torque},
        }
        tel = s["teleop"]
        # the handle's motion in the keys' (world, gripper-side) axes: eq. (18)'s forward map of a displacement
        moved = np.asarray(tel["handle_position_final"]) - p_start
        tel["handle_displacement_key_axes_m"] = forward_map_twist(np.r_[moved, 0.0, 0.0, 0.0], mapping)[:3].tolist()
        if ended["by"] in ("quit", "page_closed"):
            s["events"] = [e for e in s["events"] if e.get("event") != "reach_timeout"]
            s["events"].append({"t": ended["t"], "event": ended["by"]})
            s["outcome_detail"] = (f"the session ended ({ended['by'].replace('_', ' ')}) at t = {ended['t']:.3f} s; "
                                   + s["outcome_detail"])
        if not s["teleop"]["kept_real_time"] and session.realtime_rate > 0:
            s["teleop"]["warning"] = (f"the machine did not keep real time: {rtf:.2f}x on average (target 1x); "
                                      "the person saw the arms slower than they would move")
        if dataset is not None:
            from drake_suture.results.dataset import write_dataset

            write_dataset(dataset, {**result.logs, **logs}, s, scenario)
        if out is not None:
            folder = out.path
            run_module.write_outputs(result, scenario, folder, None, plots)
            (folder / "inputs.yaml").write_text(dump_events(record))
            out.commit()
        live.delete_buttons()
        view.finish(s)
        return result
    finally:
        if page is not None:
            page.wait_delivered(2.0)  # the verdict reaches the page before its server goes
            page.close()


def _wait_for_start(meshcat, live, view, session: Session, url: str, say) -> None:
    """Waits for a browser on the page, then for the person's start key (Enter): the page says
    to press it once Meshcat's key map has reached it, so the keys work from the first tick.
    Keys pressed while waiting are not the session's (those since the last look, 50 ms, are)."""
    print("teleop: waiting for a browser to open that page ...", file=say, flush=True)
    start = time.perf_counter()
    while meshcat.GetNumActiveConnections() == 0:
        if session.wait_timeout is not None and time.perf_counter() - start > session.wait_timeout:
            raise RuntimeError(f"no browser opened {url} within {session.wait_timeout:g} s")
        time.sleep(0.05)
    meshcat.AddButton(view.START, "Enter")
    view.waiting()
    print("teleop: browser connected; press Enter in the page to start", file=say, flush=True)
    while meshcat.GetButtonClicks(view.START) == 0:
        live.forget_clicks()
        time.sleep(0.05)
    meshcat.DeleteButton(view.START)
    print("teleop: started; running at real time", file=say, flush=True)



__all__ = ["Session", "run_teleop"]
