"""An interrupt during a run stays an interrupt, whatever the callback it lands in does with it.

Python runs a signal's handler in whatever code runs next, which in a simulation is some
system's callback inside Drake. If that callback turned the KeyboardInterrupt into another
error, the run would end with an ``aborted`` verdict and write its files over the previous
ones; if it swallowed it, the run would finish as if nobody had pressed Ctrl-C. Both are
simulated here with a real SIGINT sent to this process from inside a callback.
"""

import os
import signal
import time

import pytest

from drake_suture.run import run_scenario
from drake_suture.scenario import LoadScenario
from drake_suture.systems.supervisor import Supervisor


def _interrupt_in_supervisor(monkeypatch, at: float, then):
    """At the first supervisor tick at or after ``at`` s, a SIGINT to this process arrives while
    the callback runs; ``then(err)`` is what the callback does with the KeyboardInterrupt."""
    original = Supervisor._update
    fired = []  # the tick the signal came at, then every later tick the supervisor saw

    def update(self, context, state):
        if fired:
            fired.append(context.get_time())
        elif context.get_time() >= at:
            fired.append(context.get_time())
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1.0)  # (the handler runs here)
                pytest.fail("the SIGINT was not delivered")
            except KeyboardInterrupt as err:
                then(err)
        return original(self, context, state)

    monkeypatch.setattr(Supervisor, "_update", update)
    return fired


def _old(out):
    out.mkdir()
    (out / "summary.json").write_text('{"scenario": "old"}')


def test_an_interrupt_that_a_callback_turns_into_another_error_still_interrupts(monkeypatch, tmp_path):
    def convert(err):
        raise RuntimeError("a conversion failed") from None

    fired = _interrupt_in_supervisor(monkeypatch, 0.05, convert)
    _old(tmp_path / "out")
    with pytest.raises(KeyboardInterrupt) as info:
        run_scenario(LoadScenario(scenario_name="exp1"), tmp_path / "out", plots=False)
    assert fired and info.value.sim_time == pytest.approx(fired[0], abs=0.002)
    assert (tmp_path / "out" / "summary.json").read_text() == '{"scenario": "old"}'  # not replaced
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is given back


def test_an_interrupt_that_a_callback_swallows_still_ends_the_run_as_interrupted(monkeypatch, tmp_path):
    fired = _interrupt_in_supervisor(monkeypatch, 0.05, lambda err: None)
    _old(tmp_path / "out")
    with pytest.raises(KeyboardInterrupt) as info:
        run_scenario(LoadScenario(scenario_name="exp1"), tmp_path / "out", plots=False)
    # at once (the next step), not after the rest of the run; the time is the signal's
    assert fired and max(fired) <= fired[0] + 0.005 + 1e-9
    assert info.value.sim_time == pytest.approx(fired[0], abs=1e-9)
    assert (tmp_path / "out" / "summary.json").read_text() == '{"scenario": "old"}'


def test_a_fault_without_an_interrupt_is_still_a_verdict(monkeypatch):
    def fault(self, context, state):
        if context.get_time() >= 0.05:
            raise RuntimeError("a fault in a system")

    monkeypatch.setattr(Supervisor, "_update", fault)
    s = run_scenario(LoadScenario(scenario_name="exp1"), None, plots=False).summary
    assert s["outcome"] == "aborted" and s["outcome_reason"] == "simulation_error"
    assert s["aborted_at_s"] == pytest.approx(0.05, abs=1e-9) and "a fault in a system" in s["outcome_detail"]


def test_a_fault_at_the_first_step_is_an_aborted_verdict_not_a_crash(monkeypatch, tmp_path):
    """A system that fails at t = 0 leaves the 5 ms logs empty: the summary still says what failed."""
    from drake_suture.run import run_scenario
    from drake_suture.scenario import LoadScenario
    from drake_suture.systems.mtm_impedance import MtmImpedanceController

    def broken(self, *args, **kwargs):
        raise RuntimeError("the clamp failed")

    monkeypatch.setattr(MtmImpedanceController, "saturate", broken)  # (the torque clip of every update)
    result = run_scenario(LoadScenario(scenario_name="exp3"), tmp_path / "out", plots=False)
    s = result.summary
    assert s["outcome"] == "aborted" and s["aborted_at_s"] == 0.0, s["outcome_detail"]
    assert "the clamp failed" in s["outcome_detail"]
    assert s["optimizer"]["H"] == [] and (tmp_path / "out" / "summary.json").exists()
