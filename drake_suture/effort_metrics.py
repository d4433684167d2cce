"""Joint efforts against the dVRK's limits, from a run's logs (summary keys).

Both arms' effort limits are the dVRK's maximum joint efforts
(:data:`drake_suture.model_writer.DVRK_EFFORT_LIMITS`, the table the models are
written from); the plant clamps every actuator to them.

- MTM: the impedance controller logs the torque its law asked for before the clip
  (``mtm_torque_demand``) and which joints it clipped (``mtm_torque_saturated``);
  the torque it outputs, and the plant applies, is the clipped one.
- PSM: its joint PD is Drake's implicit PD on the discrete (SAP) plant, which
  applies ``u = clamp(K_p (q_d − q⁺) + K_d (v_d − v⁺) + u_ff, −e, e)`` with
  ``q⁺ = q + h v⁺``, ``v⁺`` the step's end velocity. The demand before the clamp is
  recomputed here from the logged state, command and gravity feedforward with the
  gains of the model table (exact: where it is inside the limits it equals the
  plant's own ``psm_net_actuation``, which a test checks); the saturation spans are
  where it exceeds the limit.

``effort_summary(logs, h)`` returns ``mtm_torque_demand_fraction`` (7: peak
``|demand| / limit``), ``mtm_torque_saturated`` (joint → [start, end] s spans),
``psm_effort_demand_fraction`` (6) and ``psm_effort_saturated`` (joint → spans).
"""

from __future__ import annotations

import numpy as np

from drake_suture.model_writer import DVRK_EFFORT_LIMITS, PSM_JOINTS

#: The logged signals this module reads (names of MakeSutureDiagram's exports).
MTM_SIGNALS = ("mtm_torque_demand", "mtm_torque_saturated")
PSM_SIGNALS = ("psm_state", "psm_command", "psm_feedforward")


def psm_pd_gains() -> tuple[np.ndarray, np.ndarray]:
    """The PSM's joint PD gains ``(K_p, K_d)`` (6,) of the model table."""
    return (np.array([j.pd[0] for j in PSM_JOINTS]), np.array([j.pd[1] for j in PSM_JOINTS]))


def psm_effort_demand(t, x, command, feedforward, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The PSM PD's effort before the plant's clamp, at every logged step but the last.

    Args:
      t: (N,) sample times [s], one per plant step ``h``.
      x: (N, 12) PSM state ``[q; v]``; command: (N, 12) desired ``[q_d; v_d]``;
      feedforward: (N, 6) gravity feedforward [N·m; N]; the command and
        feedforward logged at ``t_k`` act over the step from ``x_k`` to ``x_{k+1}``.
      h: the plant's time step [s].
    Returns:
      (times (N−1,), demand (N−1, 6)).
    """
    t, x = np.asarray(t, float), np.asarray(x, float)
    command, feedforward = np.asarray(command, float), np.asarray(feedforward, float)
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"h must be > 0 s; got {h}")
    if x.ndim != 2 or x.shape[1] != 12 or command.shape != x.shape or feedforward.shape != (len(x), 6):
        raise ValueError(f"psm logs must be (N, 12) state and command and (N, 6) feedforward; got "
                         f"{x.shape}, {command.shape}, {feedforward.shape}")
    if len(t) > 2 and not np.allclose(np.diff(t), h, rtol=0, atol=1e-9):
        raise ValueError(f"the psm logs must be sampled at the plant step h = {h:g} s")
    kp, kd = psm_pd_gains()
    q, v_next = x[:-1, :6], x[1:, 6:]
    demand = kp * (command[:-1, :6] - q - h * v_next) + kd * (command[:-1, 6:] - v_next) + feedforward[:-1]
    return t[:-1], demand


def spans(mask, t) -> list[list[float]]:
    """[start, end] times of the True runs of ``mask`` sampled at ``t``."""
    out, start = [], None
    for ti, m in zip(t, mask):
        if m and start is None:
            start = ti
        if not m and start is not None:
            out.append([float(start), float(ti)])
            start = None
    if start is not None:
        out.append([float(start), float(t[-1])])
    return out


def _by_joint(mask, t) -> dict:
    return {str(i + 1): spans(mask[:, i], t) for i in np.flatnonzero(mask.any(axis=0))}


def effort_summary(logs: dict, h: float) -> dict:
    """The effort keys of a run's summary from its logs (name → (times, data (N, n))).

    Args:
      logs: the run's logs, holding :data:`MTM_SIGNALS` and :data:`PSM_SIGNALS`.
      h: the plant's time step [s] (the PSM logs' sampling period).
    """
    missing = [name for name in MTM_SIGNALS + PSM_SIGNALS if name not in logs]
    if missing:
        raise ValueError(f"logs is missing {missing}")
    mtm_limit = np.array(DVRK_EFFORT_LIMITS["mtm"])
    psm_limit = np.array(DVRK_EFFORT_LIMITS["psm"])
    tm, demand = logs["mtm_torque_demand"]
    _, sat = logs["mtm_torque_saturated"]
    t, x = logs["psm_state"]
    _, command = logs["psm_command"]
    _, feedforward = logs["psm_feedforward"]
    tp, psm_demand = psm_effort_demand(t, x, command, feedforward, h)
    mtm_fraction = np.abs(demand).max(axis=0) / mtm_limit if len(demand) else np.zeros(7)
    psm_fraction = np.abs(psm_demand).max(axis=0) / psm_limit if len(psm_demand) else np.zeros(6)
    return {
        "mtm_torque_demand_fraction": mtm_fraction.tolist(),
        "mtm_torque_saturated": _by_joint(np.asarray(sat) > 0.5, tm),
        "psm_effort_demand_fraction": psm_fraction.tolist(),
        "psm_effort_saturated": _by_joint(np.abs(psm_demand) > psm_limit, tp),
    }


__all__ = ["MTM_SIGNALS", "PSM_SIGNALS", "effort_summary", "psm_effort_demand", "psm_pd_gains", "spans"]
