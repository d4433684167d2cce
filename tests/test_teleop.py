"""Guided teleoperation: the real page in a real browser, scripted sessions, safety bounds.

The browser test drives ``drake-suture teleop`` (a subprocess, waiting for its browser) from
headless Chromium through Playwright, presses keys in the page and reads what the run logged;
it skips, saying why, where no Chromium is installed (``.ci/run`` installs Debian's).
"""

import contextlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import drake_suture
from drake_suture import cli
from drake_suture.results.files import OutputFolder, dumps
from drake_suture.scenario import LoadScenario
from drake_suture.systems.teleop_hand import (KEYS, LEASH, MAX_HAND_FORCE, MAX_HAND_TORQUE, SPEEDS,
                                              TeleopHand, gamepad_command)
from drake_suture.teleop import Session, check_events, dump_events, load_events, run_teleop
from drake_suture.teleop.events import FIRST_HOLD, REPEAT_HOLD, MeshcatInput, ScriptInput

ROOT = Path(__file__).resolve().parent.parent
GRASP_SCRIPT = ROOT / "sims" / "teleop" / "exp3_grasp.yaml"
CHROMIUM = next((p for p in (os.environ.get("DRAKE_SUTURE_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"),
                             shutil.which("chromium-browser")) if p and Path(p).exists()), None)
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--disable-quic", "--no-first-run",
                  "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
#: summary keys that depend on the wall clock or on where the events came from
TIMING = {"wall_time_s", "real_time_factor", "build_time_s"}
SOURCE = {"input", "kept_real_time", "min_windowed_realtime_rate", "warning", "ended_by"}


def _session(scenario_text, events, tmp_path=None, **kw):
    scenario = LoadScenario(scenario_name="exp3", scenario_text=scenario_text)
    out = OutputFolder(tmp_path / "out", "--out") if tmp_path is not None else None
    return run_teleop(scenario, out, Session(headless=True, events=events, out_stream=io.StringIO(), **kw),
                      plots=False)


def _strip(d, drop=TIMING | SOURCE):
    if isinstance(d, dict):
        return {k: _strip(v, drop) for k, v in d.items() if k not in drop}
    if isinstance(d, list):
        return [_strip(v, drop) for v in d]
    return d


# --- the event language ------------------------------------------------------------------------

@pytest.mark.parametrize("events, message", [
    ([{"t": 0.5, "press": "KeyZ"}], "unknown key 'KeyZ'"),
    ([{"t": -1, "press": "KeyW"}], "t must be a number of seconds >= 0"),
    ([{"t": 0.5}], "exactly one of press, release, gamepad, quit"),
    ([{"t": 0.5, "press": "KeyW", "quit": True}], "exactly one of"),
    ([{"t": 0.5, "gamepad": {"axes": [2.0]}}], "axes must lie in \\[-1, 1\\]"),
    ({"t": 0.5}, "must be a YAML list"),
    ([{"t": 0.5, "gamepad": {"axes": 3}}], "gamepad axes and buttons must be lists of numbers"),
    ([{"t": 0.5, "gamepad": {"axes": [0.1, "x"]}}], "gamepad axes and buttons must be lists of numbers"),
    ([{"t": 0.5, "press": ["KeyW"]}], "unknown key \\['KeyW'\\]"),
    ([{"t": True, "quit": True}], "t must be a number of seconds >= 0; got True"),
])
def test_bad_events_are_refused_naming_the_event(events, message):
    with pytest.raises(ValueError, match=message):
        check_events(events)


def test_bad_input_script_is_one_line_exit_2_before_anything_runs(tmp_path, capsys):
    script = tmp_path / "s.yaml"
    script.write_text("- {t: 0.5, press: KeyW}\n- {t: nope, release: KeyW}\n")
    assert cli.main(["teleop", "exp3", "--headless", "--input-script", str(script), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "event 2: t must be a number" in err
    assert not (tmp_path / "o").exists()
    assert cli.main(["teleop", "exp3", "--headless", "--record", str(tmp_path / "no" / "r.yaml")]) == 2
    assert "--record" in capsys.readouterr().err
    (tmp_path / "o").mkdir()  # a recording inside --out would be lost when the folder is replaced: refused
    assert cli.main(["teleop", "exp3", "--headless", "--out", str(tmp_path / "o"),
                     "--record", str(tmp_path / "o" / "r.yaml")]) == 2
    assert "is inside --out" in capsys.readouterr().err


def _one_line_exit_2(argv, capsys, words, out):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and all(w in err for w in words), err
    assert not out.exists()


def test_a_binary_input_script_is_refused_naming_the_option_and_the_file(tmp_path, capsys):
    script = tmp_path / "s.yaml"
    script.write_bytes(b"\xff\xfe")
    _one_line_exit_2(["teleop", "exp3", "--headless", "--input-script", str(script), "--out", str(tmp_path / "o")],
                     capsys, [f"--input-script {script}", "not a text file"], tmp_path / "o")


def test_script_events_out_of_order_are_refused_naming_the_event(tmp_path, capsys):
    script = tmp_path / "s.yaml"
    script.write_text("- {t: 2.0, press: KeyW}\n- {t: 1.0, release: KeyW}\n")
    _one_line_exit_2(["teleop", "exp3", "--headless", "--input-script", str(script), "--out", str(tmp_path / "o")],
                     capsys, ["event 2: t 1 s comes before event 1's 2 s"], tmp_path / "o")
    # equal times keep their order
    assert check_events([{"t": 1.0, "press": "KeyW"}, {"t": 1.0, "release": "KeyW"}]) == [
        {"t": 1.0, "press": "KeyW"}, {"t": 1.0, "release": "KeyW"}]


def test_record_equal_to_out_is_refused_up_front(tmp_path, capsys, monkeypatch):
    import drake_suture.teleop as teleop

    monkeypatch.setattr(teleop, "run_teleop", lambda *a, **k: pytest.fail("the session ran"))
    out = tmp_path / "d"
    _one_line_exit_2(["teleop", "exp3", "--headless", "--input-script", str(GRASP_SCRIPT), "--record", str(out),
                      "--out", str(out)], capsys, [f"--record {out} is --out {out}"], out)


@pytest.mark.parametrize("argv, expected", [
    (["--override", "reach_timeout: 1"], 1.0),  # the override honoured
    ([], 30.0),  # teleop's own default
    (["--reach-timeout", "4"], 4.0),
])
def test_the_reach_timeout_of_override_or_option_is_the_sessions(argv, expected, tmp_path, monkeypatch):
    import drake_suture.teleop as teleop

    seen = []

    def fake(scenario, *a, **k):
        seen.append(scenario.reach_timeout)
        raise RuntimeError("stop here")

    monkeypatch.setattr(teleop, "run_teleop", fake)
    assert cli.main(["teleop", "exp3", "--headless", "--input-script", str(GRASP_SCRIPT), *argv,
                     "--out", str(tmp_path / "o")]) == 1
    assert seen == [expected]


def test_reach_timeout_in_both_override_and_option_is_refused(tmp_path, capsys):
    _one_line_exit_2(["teleop", "exp3", "--headless", "--override", "reach_timeout: 1", "--reach-timeout", "4",
                      "--out", str(tmp_path / "o")], capsys, ["--reach-timeout 4", "--override's reach_timeout"],
                     tmp_path / "o")


def test_recorded_events_read_back_exactly(tmp_path):
    events = check_events([{"t": 0.1 + 0.2, "press": "KeyW"}, {"t": 1 / 3, "release": "KeyW"},
                           {"t": 0.4, "gamepad": {"axes": [0.5, -1.0], "buttons": [0.0, 1.0]}},
                           {"t": 2.0, "quit": True}])
    (tmp_path / "r.yaml").write_text(dump_events(events))
    assert load_events(tmp_path / "r.yaml") == events


def test_gamepad_mapping_and_deadzone():
    cmd, trigger = gamepad_command([0.05, -1.0, 0.0, 1.0], [0, 0, 0, 0, 0, 1.0, 0, 0.8])
    np.testing.assert_array_equal(cmd, [0.0, 1.0, -1.0, 0.0, 1.0, -0.0])
    assert trigger == 0.8


class _Clicks:
    """Meshcat's two calls the page adapter makes, with click counts the test sets (a browser
    delivers them in the browser test below; here their timing is exact)."""

    def __init__(self):
        self.clicks, self.buttons = {}, []

    def AddButton(self, name, keycode):
        self.buttons.append((name, keycode))

    def GetButtonClicks(self, name):
        return self.clicks.get(name, 0)

    def GetGamepad(self):
        from types import SimpleNamespace

        return SimpleNamespace(index=None, axes=[], button_values=[])


def test_page_clicks_become_presses_and_releases_with_the_documented_hold_times():
    """A tap is held FIRST_HOLD; clicks repeated like a browser's auto-repeat keep the key
    held, released REPEAT_HOLD after the last; every key of the map has its button."""
    m = _Clicks()
    now = [0.0]
    adapter = MeshcatInput(m, clock=lambda: now[0])  # (wall time = simulated time here)
    assert {code for _, code in m.buttons} == set(KEYS)
    label = dict((code, name) for name, code in m.buttons)["KeyW"]
    ticks = np.round(np.arange(0.0, 3.0, 0.005), 9)
    events = []
    for t in ticks:
        if abs(t - 0.5) < 1e-9 or 1.5 - 1e-9 <= t <= 2.0 and round(t / 0.005) % 7 == 0:  # a tap, then ~30 Hz
            m.clicks[label] = m.clicks.get(label, 0) + 1
        now[0] = float(t)
        events += adapter.poll(float(t))
    first_repeat = next(t for t in ticks if 1.5 - 1e-9 <= t and round(t / 0.005) % 7 == 0)
    last = max(t for t in ticks if t <= 2.0 and round(t / 0.005) % 7 == 0)
    assert [e.get("press") or e.get("release") for e in events] == ["KeyW"] * 4
    assert events[0] == {"t": 0.5, "press": "KeyW"}
    assert events[1]["release"] == "KeyW" and events[1]["t"] == pytest.approx(0.5 + FIRST_HOLD, abs=5e-3)
    assert events[2] == {"t": first_repeat, "press": "KeyW"}
    assert events[3]["t"] == pytest.approx(last + REPEAT_HOLD, abs=5e-3)


def test_two_taps_of_a_key_are_two_presses_when_the_session_runs_slower_than_real_time():
    """At 0.25x real time two taps of G 1 s apart (wall) are 0.25 s apart in simulated time: the hold
    times run on the wall clock, so they are two presses (two toggles), not one."""
    m = _Clicks()
    wall = [0.0]
    adapter = MeshcatInput(m, clock=lambda: wall[0])
    label = dict((code, name) for name, code in m.buttons)["KeyG"]
    presses = []
    for k in range(400):  # 2 s of simulated time at 5 ms ticks, 8 s of wall time
        t, wall[0] = k * 0.005, k * 0.005 / 0.25
        if k in (40, 90):  # wall 0.8 s and 1.8 s
            m.clicks[label] = m.clicks.get(label, 0) + 1
        presses += [e for e in adapter.poll(t) if e.get("press") == "KeyG"]
    assert [e["t"] for e in presses] == [pytest.approx(0.2), pytest.approx(0.45)]


# --- scripted sessions ---------------------------------------------------------------------------

def test_scripted_session_reaches_the_needle_grasps_and_completes_the_stitch(tmp_path):
    """The shipped exp3 session: 4 cm along the approach, the hand relaxed so that the guidance
    leads the jaws to z*, the close key: a grasp near the optimizer's z* and a completed stitch;
    replaying the session's own record gives the same summary."""
    from drake_suture.kinematics.grasp import optimize

    scenario = LoadScenario(scenario_name="exp3")
    z_star = optimize(scenario.scene, None, num_samples=scenario.num_samples, lam=scenario.lam,
                      limits=scenario.joint_limits()).z_star
    result = _session("reach_timeout: 30", load_events(GRASP_SCRIPT), tmp_path)
    s = result.summary
    assert s["outcome"] == "completed", s["outcome_detail"]
    assert s["stitch_progress_final"] == 1.0
    np.testing.assert_allclose(s["grasp_z"], z_star, atol=0.02)  # the guidance led the relaxed hand to z*
    grasp = next(e for e in s["events"] if e["event"] == "grasp")
    assert 3.8 <= grasp["t"] <= 3.85  # closed by the pinch (Space held 3.8–3.85 s), not before ...
    t, check = result.logs["grasp_check"]
    tol = [scenario.grasp_position_tolerance, scenario.grasp_angle_tolerance, scenario.grasp_speed_tolerance]
    within = (t < 3.8) & np.all(check[:, :3] < tol, axis=1)
    assert within.sum() > 10 and not np.any(check[within, 3] > 0.5)  # ... though the jaws were ready earlier
    assert s["teleop"]["ended_by"] == "done" and s["teleop"]["input_events"] == 8
    files = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert files["outcome"] == "completed"
    assert load_events(tmp_path / "out" / "inputs.yaml")[0] == {"t": 0.1, "press": "KeyF"}


@pytest.mark.realtime
def test_empty_session_with_quit_at_4_s_runs_at_real_time():
    s = _session(None, [{"t": 4.0, "quit": True}]).summary
    assert s["teleop"]["ended_by"] == "quit"
    assert s["teleop"]["max_target_speed_m_s"] == 0.0  # no key: the target stays put ...
    assert 0.05 < s["teleop"]["max_handle_speed_m_s"] < 0.1  # ... and the guidance alone moves the handle
    assert s["sim_time_s"] == pytest.approx(4.005, abs=1e-9)  # the quit tick's update, seen at the next tick
    rtf = s["real_time_factor"]
    assert rtf < 1.02  # never ahead of the wall clock: the pacing
    if rtf < 0.85:  # this shared machine's speed swings ~1.5x within a minute: the best of two paced sessions
        again = _session(None, [{"t": 4.0, "quit": True}]).summary["real_time_factor"]
        assert again < 1.02
        rtf = max(rtf, again)
    if rtf < 0.85:  # too slow: the machine, or this code? the same session unpaced, right now, says which
        unpaced = _session(None, [{"t": 4.0, "quit": True}], realtime_rate=0.0).summary["real_time_factor"]
        if unpaced < 1.0:  # (pacing caps the fast stretches at 1x and cannot bank them for the slow ones)
            pytest.skip(f"this machine runs the closed loop at only {unpaced:.2f}x real time right now "
                        f"(loaded): real time cannot be kept (paced: {rtf:.2f}x)")
        pytest.fail(f"paced at {rtf:.2f}x real time although the loop runs at {unpaced:.2f}x unpaced")
    assert any(e["event"] == "quit" for e in s["events"]) and "the session ended (quit)" in s["outcome_detail"]


def test_held_keys_and_a_stuck_stick_stay_within_the_bounds():
    """Every translation and rotation key held at once at the fast speed, then a gamepad with
    both sticks stuck at full and a shoulder button held: the target's speed, the hand's wrench,
    the guidance's rendered wrench and the handle speed stay within their limits."""
    held = ["KeyD", "KeyW", "KeyE", "KeyI", "KeyU", "KeyJ"]
    events = ([{"t": 0.0, "press": "KeyF"}] + [{"t": 0.05, "press": k} for k in held]
              + [{"t": 1.0, "release": k} for k in held]
              + [{"t": 1.0, "gamepad": {"axes": [1.0, 1.0, 1.0, 1.0], "buttons": [0, 0, 0, 0, 1, 0, 0, 0]}},
                 {"t": 2.0, "quit": True}])
    result = _session(None, events)
    s, tel = result.summary, result.summary["teleop"]
    v_fast, w_fast = SPEEDS["fast"]
    assert v_fast * 0.99 <= tel["max_target_speed_m_s"] <= v_fast + 1e-9  # reached, and bounded
    assert w_fast * 0.99 <= tel["max_target_angular_speed_rad_s"] <= w_fast + 1e-9
    assert tel["max_hand_force_n"] <= MAX_HAND_FORCE + 1e-9 and tel["max_hand_torque_nm"] <= MAX_HAND_TORQUE + 1e-9
    assert tel["max_target_lead_m"] <= LEASH[0] + 1e-12 and tel["max_target_lead_rad"] <= LEASH[1] + 1e-12
    print("teleop bounds:", {k: v for k, v in tel.items() if k.startswith("max_")})
    lim = tel["limits"]
    assert tel["max_rendered_force_n"] <= lim["rendered_force_n"] + 1e-9
    assert tel["max_rendered_torque_nm"] <= lim["rendered_torque_nm"] + 1e-9
    # the handle: no faster than the guidance's own pull (< 0.1 m/s, the quit-at-4 s session
    # above, where no key moves the target) plus the fast target speed
    assert tel["max_handle_speed_m_s"] < 0.1 + v_fast
    assert s["outcome"] != "aborted"
    moved = np.asarray(tel["handle_displacement_key_axes_m"])
    assert np.linalg.norm(moved) > 0.02  # the keys and the stick did move it


def test_a_blocked_handle_stops_the_target_at_the_leash_and_the_wrench_at_its_caps():
    """TeleopHand alone against a handle that cannot move (an arm at its limit, a hand pushing
    a held MTM): a move key and a turn key held for 2 s at the fast speed take the target to the
    leash (3 cm, 0.5 rad) and no further; a stiff coupling (1000 N/m, 1 N·m/rad) asks for
    30 N and 0.5 N·m there, the hand's wrench stays at its 10 N / 0.3 N·m caps."""
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import Simulator

    events = check_events([{"t": 0.0, "press": "KeyF"}, {"t": 0.0, "press": "KeyD"}, {"t": 0.0, "press": "KeyU"}])
    hand = TeleopHand(ScriptInput(events), np.eye(3), 1.0, (1000.0, 1.0), (10.0, 0.05))
    context = hand.CreateDefaultContext()
    X_h = RigidTransform([0.3, 0.9, 0.0])
    hand.GetInputPort("handle_pose").FixValue(context, X_h)
    hand.GetInputPort("handle_velocity").FixValue(context, np.zeros(6))
    simulator = Simulator(hand, context)
    simulator.AdvanceTo(0.5)  # 1.5 cm, 0.375 rad: inside the leash, on its way
    lead = hand.GetOutputPort("target_lead").Eval(context)
    np.testing.assert_allclose(lead, [SPEEDS["fast"][0] * 0.5, SPEEDS["fast"][1] * 0.5], rtol=0.02)
    simulator.AdvanceTo(2.0)
    lead = hand.GetOutputPort("target_lead").Eval(context)
    np.testing.assert_allclose(lead, LEASH, rtol=1e-9)
    X_t = hand.GetOutputPort("target_pose").Eval(context)
    np.testing.assert_allclose(X_t.translation() - X_h.translation(), [LEASH[0], 0, 0], atol=1e-12)  # along +x
    w = hand.GetOutputPort("handle_wrench").Eval(context)
    assert np.linalg.norm(w[:3]) == pytest.approx(MAX_HAND_FORCE) and np.linalg.norm(w[3:]) == pytest.approx(MAX_HAND_TORQUE)
    np.testing.assert_allclose(w[:3] / np.linalg.norm(w[:3]), [1, 0, 0], atol=1e-9)


# --- the real page in a real browser -------------------------------------------------------------

#: navigator.getGamepads() for the page: one standard gamepad while window.__pad is set, whose
#: rumble motor (vibrationActuator) records each effect the page plays with the page's simulated
#: time; and a record of the status line's texts, in order
_GAMEPAD = """
window.__pad = null;
window.__rumble = [];
window.__statuses = [];
const actuator = {
  type: "dual-rumble",
  playEffect(type, p) {
    const s = (window.teleopPage || {}).state || {};
    window.__rumble.push({type: type, t: s.t, kind: s.kind, strong: p.strongMagnitude, weak: p.weakMagnitude,
                          duration: p.duration});
    return Promise.resolve("complete");
  },
  reset() { window.__rumble.push({reset: true}); return Promise.resolve("complete"); },
};
navigator.getGamepads = () => {
  const p = window.__pad;
  if (!p) return [null];
  const buttons = Array.from({length: 17}, (_, i) => ({value: i === 7 ? p.trigger : 0, pressed: false}));
  return [{index: 0, id: "test pad", connected: true, axes: p.axes, buttons: buttons, vibrationActuator: actuator}];
};
document.addEventListener("DOMContentLoaded", () => {
  new MutationObserver(() => {
    const e = document.getElementById("teleop-status-line");
    const seen = window.__statuses;
    if (e && seen[seen.length - 1] !== e.textContent) seen.push(e.textContent);
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
});
"""


def _start_teleop(tmp_path, *extra):
    # the package these tests import (installed, or the source tree in a development install), run
    # from outside the source tree (`-m` puts the working folder first on the path): its numba cache
    # is the one `drake-suture compile` wrote, so the session starts without compiling
    package_root = Path(drake_suture.__file__).resolve().parent.parent
    env = dict(os.environ, PYTHONPATH=str(package_root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-u", "-m", "drake_suture.cli", "teleop", "exp3", "--no-plots",
                             "--out", str(tmp_path / "live"), "--record", str(tmp_path / "live.yaml"),
                             "--wait-timeout", "60", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=str(tmp_path))
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)  # (list.extend: line by line)
    reader.start()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        m = re.search(r"the page at (http://\S+)", "".join(lines))
        if m:
            return proc, m.group(1), lines, reader
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("teleop printed no page URL:\n" + "".join(lines))


@contextlib.contextmanager
def _teleop_in_browser(playwright, tmp_path, viewport: dict, *extra):
    """``drake-suture teleop exp3`` in a subprocess and its page in headless Chromium with the
    test's gamepad (headless Chromium has none); yields (page, the process's output lines, the
    process). Leaving closes the browser and waits for the process to end."""
    proc, url, lines, reader = _start_teleop(tmp_path, *extra)
    try:
        with playwright.sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
            browser = p.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, args=CHROMIUM_FLAGS, headless=True, viewport=viewport)
            page = browser.new_page()
            page.add_init_script(_GAMEPAD)
            page.goto(url)
            yield page, lines, proc
            browser.close()
        proc.wait(timeout=60)
        reader.join(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _page_time(page) -> float:
    """The simulated time of the page's newest state."""
    return float(page.evaluate("(window.teleopPage.state || {}).t || 0"))


def _status_line(page) -> str:
    return page.inner_text("#teleop-status-line")


def _wait_status(page, text: str, timeout: float, hold=None) -> str:
    """Waits until the page's status line contains ``text`` (pressing the key ``hold`` every
    50 ms meanwhile, like a browser's auto-repeat); returns the line."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = _status_line(page)
        if text in line:
            return line
        if hold:
            page.keyboard.press(hold)
        time.sleep(0.05)
    raise AssertionError(f"the status line never said {text!r}; it says {_status_line(page)!r}")


def _start_on_enter(page, lines) -> None:
    """The page says to press Enter once its key map works; the simulation waits until then."""
    _wait_status(page, "Press Enter to start", 90)
    time.sleep(0.5)
    assert "started" not in "".join(lines), "".join(lines)  # the clock has not started without the key
    page.keyboard.press("Enter")


@pytest.mark.realtime
@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("DRAKE_SUTURE_REQUIRE_BROWSER"),
                    reason="no Chromium found (/usr/bin/chromium): install Debian's "
                    "`chromium` package (apt-get install -y chromium) to run the browser test")
def test_browser_keys_in_the_page_move_the_handle_and_a_closed_page_ends_the_run(tmp_path):
    """teleop waits for its page; in headless Chromium the fast key and then +y held (key presses
    repeated like a browser's auto-repeat) together with a gamepad stick stuck at full +y move
    the MTM handle along R_c·ŷ (the guidance off, so nothing else moves it) no faster than the
    fast speed; the canvas is not blank; closing the page ends the run with its files written;
    replaying the recorded events gives the same summary."""
    if os.environ.get("DRAKE_SUTURE_REQUIRE_BROWSER"):  # (CI: the browser test must run)
        assert CHROMIUM is not None, "DRAKE_SUTURE_REQUIRE_BROWSER is set but no Chromium was found"
        import playwright.sync_api as _  # noqa: F401  (fails, not skips, without the test extra)
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (the test extra)")
    with _teleop_in_browser(playwright, tmp_path, {"width": 560, "height": 360}, "--no-guidance") as (page, lines, proc):
        page.wait_for_selector("canvas", timeout=30000)
        page.get_by_text("Open Controls", exact=True).click()  # the key map
        page.wait_for_selector("text=KeyW: move +y", timeout=30000)
        page.mouse.click(300, 100)  # focus the scene
        _start_on_enter(page, lines)
        page.keyboard.press("KeyF")
        page.evaluate("window.__pad = {axes: [0, -1, 0, 0], trigger: 0}")  # left stick stuck full up (+y)
        t0, deadline = _page_time(page), time.monotonic() + 90
        # 0.6 s (simulated) of a held key, along the stick, and at least five rumble effects (the
        # page's 100 ms timer runs late while the browser renders on a loaded machine)
        while (_page_time(page) < t0 + 0.6 or _running_rumbles(page) < 5) and time.monotonic() < deadline:
            page.keyboard.press("KeyW")
            time.sleep(0.05)
        page.evaluate("window.__pad = null")  # unplugged
        time.sleep(0.5)
        shot = tmp_path / "scene.png"
        canvases = page.locator("canvas")  # the scene's WebGL canvas is the largest (Meshcat's stats one is 80x48)
        boxes = [(canvases.nth(i).bounding_box() or {"width": 0, "height": 0}) for i in range(canvases.count())]
        k = max(range(len(boxes)), key=lambda i: boxes[i]["width"] * boxes[i]["height"])
        assert boxes[k]["width"] >= 300 and boxes[k]["height"] >= 200, boxes
        canvases.nth(k).screenshot(path=str(shot))
        rumble = page.evaluate("window.__rumble")
    # (the page went away mid-run)
    log = "".join(lines)
    assert proc.returncode == 0, log
    assert "waiting for a browser" in log and "press Enter in the page to start" in log and "started" in log, log

    from PIL import Image

    pixels = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert pixels.std() > 10.0, f"the scene's canvas looks blank (pixel std {pixels.std():.1f})"

    s = json.loads((tmp_path / "live" / "summary.json").read_text())
    tel = s["teleop"]
    assert tel["ended_by"] == "page_closed" and tel["input"] == "page"
    events = load_events(tmp_path / "live.yaml")
    presses = [e for e in events if e.get("press") == "KeyW"]
    fast = [e["t"] for e in events if e.get("press") == "KeyF"]
    assert len(fast) == 1 and presses and fast[0] <= presses[0]["t"], events  # (one tick may hold both)
    assert events[-1].get("quit") is True and events[-1]["t"] == pytest.approx(tel["ended_at_s"] - 0.005), events
    pads = [e["gamepad"] for e in events if "gamepad" in e]
    assert pads[0]["axes"] == [0.0, -1.0, 0.0, 0.0] and pads[-1] == {"axes": [], "buttons": []}, pads
    moved = np.asarray(tel["handle_displacement_key_axes_m"])  # in the keys' axes: +y asked
    held = sum(e["t"] for e in events if e.get("release") == "KeyW") - sum(e["t"] for e in presses)
    assert moved[1] > 0.5 * SPEEDS["fast"][0] * held > 0.005, (moved, held)
    assert abs(moved[0]) < 0.3 * moved[1] and abs(moved[2]) < 0.3 * moved[1], moved
    assert tel["max_target_speed_m_s"] <= SPEEDS["fast"][0] + 1e-9

    replayed = _session("{reach_timeout: 30, guidance: false}", events)
    replay = json.loads(dumps(replayed.summary))
    # the gamepad was connected: the page rumbled it with what the MTM rendered (the guidance
    # off, the impedance's small residual wrench)
    _check_rumble(rumble, replayed, tel["limits"]["rendered_force_n"], min_effects=5)
    assert replay["teleop"]["input"] == "script" and replay["teleop"]["ended_by"] == "quit"
    # the same session, but for how it ended: the page's close came as the recorded quit
    s["events"] = [dict(e, event="quit") if e["event"] == "page_closed" else e for e in s["events"]]
    s["outcome_detail"] = s["outcome_detail"].replace("(page closed)", "(quit)")
    assert _strip(replay) == _strip(s)


def _pixels_near_centre(png, which: str) -> int:
    """How many pixels of the middle half (each way) of a screenshot are the ghost's green, the
    ready ghost's yellow or the instrument's black (the page's background is never darker than
    its bottom colour, 0.32 grey, and carries no saturated hue)."""
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    h, w = img.shape[:2]
    r, g, b = np.moveaxis(img[h // 4:3 * h // 4, w // 4:3 * w // 4], -1, 0)
    mask = {"green": (g > r + 40) & (g > b + 40),
            "yellow": (r > 150) & (g > 120) & (b < r - 90),
            "black": np.maximum(np.maximum(r, g), b) < 45}[which]
    return int(mask.sum())


def _running_rumbles(page) -> int:
    """How many rumble effects the page has played while the session ran."""
    return int(page.evaluate("window.__rumble.filter(r => r.strong !== undefined && r.kind === 'running').length"))


def _check_rumble(rumble, replayed, limit: float, min_effects: int) -> list:
    """Each rumble effect the page played while the session ran: both motors at the rendered
    force over its limit, the force the replayed session logged at the effect's simulated time
    (the page's state's t, a logged tick). Returns those effects."""
    t_log, rendered = replayed.logs["rendered_wrench"]
    played = [r for r in rumble if "strong" in r and r["kind"] == "running"]
    assert len(played) >= min_effects, rumble
    for r in played:
        k = int(np.argmin(np.abs(t_log - r["t"])))
        assert abs(t_log[k] - r["t"]) < 1e-6, r
        expected = min(1.0, float(np.linalg.norm(rendered[k, :3])) / limit)
        assert r["type"] == "dual-rumble" and r["strong"] == r["weak"] and r["duration"] == 150, r
        assert abs(r["strong"] - expected) < 1e-3, (r, expected)
    return played


def _status_bar_in_view(page, width: int, height: int) -> None:
    box = page.locator("#teleop-status").bounding_box()
    assert box and box["y"] >= 0 and box["y"] + box["height"] <= height and box["x"] >= 0, (box, width, height)
    assert page.evaluate("[window.scrollX, window.scrollY, document.scrollingElement.scrollTop]") == [0, 0, 0]


@pytest.mark.realtime
@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("DRAKE_SUTURE_REQUIRE_BROWSER"),
                    reason="no Chromium found (/usr/bin/chromium): install Debian's "
                    "`chromium` package (apt-get install -y chromium) to run the browser test")
def test_browser_session_starts_on_enter_guides_the_grasp_and_ends_with_the_verdict_on_the_page(tmp_path):
    """A guided session in the real page at 1280x800: it waits for Enter (the page says so); the
    camera frames the jaws and the ghost; the status line says what to do next in each phase
    (toward the green ghost; a pinch on nothing says by how much it missed; close the gripper
    once the jaws are within the tolerances, the ghost turned yellow; stitching; the verdict),
    stays in view at 1280x800 and 1920x1080, and Space never scrolls; the connected gamepad
    rumbles with the rendered guidance force over its limit, checked against the same session
    replayed headless (its logged rendered force at each rumble's simulated time)."""
    if os.environ.get("DRAKE_SUTURE_REQUIRE_BROWSER"):
        assert CHROMIUM is not None, "DRAKE_SUTURE_REQUIRE_BROWSER is set but no Chromium was found"
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (the test extra)")
    shots = {k: tmp_path / f"{k}.png" for k in ("start", "ready")}
    with _teleop_in_browser(playwright, tmp_path, {"width": 1280, "height": 800}, "--reach-timeout", "20") as (
            page, lines, proc):
        page.evaluate("window.__pad = {axes: [0, 0, 0, 0], trigger: 0}")  # a gamepad at rest: rumble on
        _wait_status(page, "Press Enter to start", 90)
        page.locator("canvas").first.wait_for()
        time.sleep(1.0)  # (the scene's last frame drawn)
        page.screenshot(path=str(shots["start"]))
        _status_bar_in_view(page, 1280, 800)
        # the run in a smaller window: the browser renders in software on the simulation's cores
        page.set_viewport_size({"width": 720, "height": 450})
        _start_on_enter(page, lines)
        _wait_status(page, "Move the jaws toward the green ghost", 60)
        page.keyboard.press("KeyP")  # away from the console: the page says so
        _wait_status(page, "Away from the console", 60)
        time.sleep(0.6)  # (two taps of a key within 0.55 s are one)
        page.keyboard.press("KeyP")  # back
        _wait_status(page, "Move the jaws toward the green ghost", 60)
        page.keyboard.press("Space")  # far from the needle: a pinch on nothing
        page.keyboard.press("KeyF")
        missed = _wait_status(page, "The pinch missed", 60, hold="KeyR")  # relaxed: the guidance leads
        _status_bar_in_view(page, 720, 450)  # Space did not scroll
        _wait_status(page, "Close the gripper: Space", 120, hold="KeyR")
        page.screenshot(path=str(shots["ready"]))
        page.keyboard.press("Space")
        _wait_status(page, "Stitching", 60)
        verdict = _wait_status(page, "Verdict:", 120)
        for width, height in ((1280, 800), (1920, 1080)):
            page.set_viewport_size({"width": width, "height": height})
            page.keyboard.press("Space")
            _status_bar_in_view(page, width, height)
        rumble, statuses = page.evaluate("window.__rumble"), page.evaluate("window.__statuses")
    log = "".join(lines)
    assert proc.returncode == 0, log
    s = json.loads((tmp_path / "live" / "summary.json").read_text())
    assert s["outcome"] == "completed" and s["teleop"]["ended_by"] == "done", s["outcome_detail"]
    assert verdict.startswith("Verdict: completed") and s["outcome_detail"] in verdict, verdict
    order = ["Press Enter to start", "Move the jaws toward the green ghost", "Away from the console", "The pinch missed",
             "Close the gripper: Space", "Stitching", "Verdict: completed"]
    firsts = [next(i for i, line in enumerate(statuses) if text in line) for text in order]
    assert firsts == sorted(firsts), statuses

    # the framed view: the ghost and the instrument in the middle of the window at the start, the
    # ghost yellow when the jaws were within the tolerances (the camera follows without zooming:
    # at 720x450 the ghost's yellow covers some 50 pixels there, the view's other parts none)
    assert _pixels_near_centre(shots["start"], "green") > 100, "the green ghost is not near the middle"
    assert _pixels_near_centre(shots["start"], "black") > 500, "the instrument is not near the middle"
    assert _pixels_near_centre(shots["ready"], "yellow") > 20, "the ready ghost is not yellow near the middle"

    replay = _session("{reach_timeout: 20}", load_events(tmp_path / "live.yaml"))
    assert _strip(json.loads(dumps(replay.summary))) == _strip(s)  # the same session, tick for tick
    # what the pinch missed by: the jaws' distance to the needle during its close window
    t_check, check = replay.logs["grasp_check"]
    press = next(e["t"] for e in load_events(tmp_path / "live.yaml") if e.get("press") == "Space")
    window = (t_check >= press - 1e-9) & (t_check <= press + 0.1)  # the pinch closes at once; the page looks every 35 ms
    e_mm = float(re.search(r"([\d.]+) mm from the needle", missed).group(1))
    assert 1e3 * check[window, 0].min() - 0.05 <= e_mm <= 1e3 * check[window, 0].max() + 0.05, (missed, check[window])
    played = _check_rumble(rumble, replay, s["teleop"]["limits"]["rendered_force_n"], min_effects=20)
    assert max(r["strong"] for r in played) > 0.5  # the guidance pulled: felt


# --- the page's server ---------------------------------------------------------------------------

def _this_machines_address():
    """A non-loopback IPv4 address of this machine (None without one): the UDP socket's
    connect sends nothing, it only picks the interface of the route."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("198.51.100.1", 9))  # (a documentation address: nothing is sent)
            address = s.getsockname()[0]
        except OSError:
            return None
    return None if address.startswith("127.") else address


def test_the_page_is_meshcats_own_with_the_overlay_and_receives_the_newest_state():
    """The served page is pydrake's meshcat.html with its websocket on Meshcat's port and the
    overlay's script and stylesheet; Meshcat's script is pydrake's; a page listening on /state
    receives each published state, and wait_delivered returns once it has the newest."""
    from urllib.request import urlopen

    from pydrake.common import FindResourceOrThrow
    from pydrake.geometry import Meshcat

    from drake_suture.teleop.page import PageServer

    meshcat = Meshcat()
    page = PageServer(meshcat.port(), "localhost", range(meshcat.port() + 1, 7100))
    try:
        assert page.port > meshcat.port() and page.url() == f"http://localhost:{page.port}/"
        html = urlopen(page.url(), timeout=10).read().decode()
        assert f'location.hostname + ":{meshcat.port()}/"' in html and "location.toString()" not in html
        assert 'src="teleop.js"' in html and 'href="teleop.css"' in html
        js = Path(FindResourceOrThrow("drake/geometry/meshcat.js")).read_bytes()
        assert urlopen(page.url() + "meshcat.js", timeout=10).read() == js
        assert b"vibrationActuator" in urlopen(page.url() + "teleop.js", timeout=10).read()
        with urlopen(page.url() + "state", timeout=10) as stream:
            def next_state():
                while True:
                    line = stream.readline()
                    if line.startswith(b"data: "):
                        return json.loads(line[6:])

            assert next_state() == {}  # nothing published yet
            page.publish({"kind": "running", "status": "Stitching", "t": 1.25, "force_n": 2.0})
            assert next_state() == {"kind": "running", "status": "Stitching", "t": 1.25, "force_n": 2.0}
            page.publish({"kind": "ended", "status": "Verdict: completed"})
            assert page.wait_delivered(10.0) and next_state()["status"] == "Verdict: completed"
            assert page.pages() == 1
    finally:
        page.close()


def test_host_everywhere_serves_the_page_on_this_machines_address():
    from urllib.request import urlopen

    from drake_suture.teleop.page import PageServer

    address = _this_machines_address()
    if address is None:
        pytest.skip("this machine has no address but the loopback one")
    page = PageServer(7000, "0.0.0.0", range(7001, 7100))
    try:
        assert b"teleop.js" in urlopen(f"http://{address}:{page.port}/", timeout=10).read()
    finally:
        page.close()


def test_host_goes_to_meshcat_and_the_page_and_a_bad_one_is_refused(tmp_path, capsys, monkeypatch):
    import drake_suture.teleop as teleop

    seen = {}

    def fake(scenario, out, session, meshcat=None, **kw):
        seen.update(session=session.host, meshcat=meshcat.web_url())
        raise RuntimeError("stop here")

    monkeypatch.setattr(teleop, "run_teleop", fake)
    assert cli.main(["teleop", "exp3", "--host", "0.0.0.0", "--out", str(tmp_path / "o")]) == 1
    assert seen["session"] == "0.0.0.0" and seen["meshcat"].startswith("http://0.0.0.0:"), seen
    capsys.readouterr()
    _one_line_exit_2(["teleop", "exp3", "--host", "203.0.113.7", "--out", str(tmp_path / "o")], capsys,
                     ["--host '203.0.113.7'", "not an IPv4 address of this machine"], tmp_path / "o")
    _one_line_exit_2(["teleop", "exp3", "--host", "no-such-host.invalid", "--out", str(tmp_path / "o")], capsys,
                     ["--host 'no-such-host.invalid'", "not an address or host name"], tmp_path / "o")
