"""Gymnasium environments of the suture task (needs the ``gym`` extra: ``gymnasium``).

Importing this module registers, in gymnasium's registry:

``DrakeSuture-Reach-v0`` (:class:`ReachEnv`, a :class:`pydrake.gym.DrakeGymEnv`)
    The agent is the operator's hand on the MTM handle: each step (``time_step``, 50 ms)
    it holds a wrench ``[f; τ]`` (world frame) on the handle, the action in ``[-1, 1]⁶``
    scaled to teleop's hand bounds (:data:`~drake_suture.systems.teleop_hand.MAX_HAND_FORCE`
    10 N, :data:`~drake_suture.systems.teleop_hand.MAX_HAND_TORQUE` 0.3 N·m). The guidance
    (the impedance controller toward the optimizer's grasp) acts as in a run. The observation
    (:data:`REACH_OBSERVATION`, 36 numbers) is the MTM state ``[q; v]`` (14), the PSM state
    ``[q; v]`` (12), the needle's pose estimate ``[x, y, z, qw, qx, qy, qz]`` (7), the
    optimizer's grasp z* ``[n, α]`` (2) and the task's phase (1, the index in
    :data:`drake_suture.systems.supervisor.PHASES`). The episode ends at the grasp verdict:
    the gripper closes on the needle (the needle is locked into the jaws inside ``step``,
    as a run does), or the reach times out (``reach_timeout``), or a fault stops it.
    Reward: each step ``−shaping · Δt · (e_p / 1 cm + e_a / 1 rad)``, ``e_p`` and ``e_a`` the
    jaws' distance and angle to the needle manifold at the step's end (the supervisor's
    ``grasp_check``); at the end the verdict's reward (:func:`verdict_reward`). With
    ``finish_stitch`` (the default) the last step runs the stitch from the grasp to the run's
    end (the agent has no part in it), so that the verdict is the run's own; ``info`` then
    holds the run's ``summary``.

``DrakeSuture-GraspChoice-v0`` (:class:`GraspChoiceEnv`)
    One step: the action is the grasp z = ``[n, α]`` on the needle manifold; the run is
    simulated to its end and the reward is the verdict's (:func:`verdict_reward`). With
    ``reach`` (the default) the run is the full one: the study's simulated operator, without
    guidance, reaches for z and the gripper closes where the jaws are; without, it starts
    grasped at z (the stitch alone). The observation (:data:`CHOICE_OBSERVATION`,
    18) is the needle's rest pose (7), the stitch's ``p_i``, ``p_e``, ``c`` (9) and the
    scene's optimizer start ``z0`` (2).

Both take the scenario (a name of the shipped scenarios, or a
:class:`~drake_suture.scenario.SutureScenario`; default ``exp3``) and the scene's seed through
``reset(options={"scenario": ..., "seed": ...})``; without an option seed, ``reset(seed=S)``'s
``S`` is the scene's seed, else one is drawn from the environment's generator. The scene is
drawn as the study draws operator 0 of a study seeded with it
(:meth:`drake_suture.study.OperatorDistribution.sample`, :func:`drake_suture.study.operator_scenario`:
the intended grasp, which places the reach's start, the tracker's noise and latency, the
seeds; the hand's gains and tremor apply to GraspChoice's simulated operator only), so the
same seed gives the same episode.

Gymnasium 1.x loads no plugins from entry points: ``import drake_suture.gym`` registers the
environments, and ``gymnasium.make("drake_suture.gym:DrakeSuture-Reach-v0")`` imports it itself.
"""

from __future__ import annotations

import math
import time

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as err:  # (the environments are an optional extra)
    raise ImportError(f"drake_suture.gym needs the gym extra ({err.name} is not installed): "
                      "pip install 'drake_suture[gym]'") from None
from pydrake.gym import DrakeGymEnv
from pydrake.systems.analysis import SimulatorStatus
from pydrake.systems.primitives import Gain, Multiplexer

from drake_suture.kinematics.needle import ALPHA_MAX, ALPHA_MIN, N_STAR
from drake_suture.systems.teleop_hand import MAX_HAND_FORCE, MAX_HAND_TORQUE

REACH_ID = "DrakeSuture-Reach-v0"
CHOICE_ID = "DrakeSuture-GraspChoice-v0"
#: The Reach observation's parts, in order: (name, size).
REACH_OBSERVATION = (("mtm_state", 14), ("psm_state", 12), ("needle_pose_estimate", 7), ("grasp", 2), ("phase", 1))
#: The GraspChoice observation's parts, in order: (name, size).
CHOICE_OBSERVATION = (("needle_rest_pose", 7), ("stitch_points", 9), ("z0", 2))
#: The hand's wrench for an action of 1 on each axis: [N] × 3, [N·m] × 3.
WRENCH_SCALE = np.array([MAX_HAND_FORCE] * 3 + [MAX_HAND_TORQUE] * 3)
#: The shaped term's length scales: the jaws' distance [m] and angle [rad] to the manifold.
SHAPING_SCALES = (0.01, 1.0)


def verdict_reward(summary: dict) -> float:
    """The reward of a run's verdict: ``1 + m`` for ``completed`` (``m`` the smallest joint
    margin of the stitch, as a fraction of the joint's range: a grasp with room to spare
    scores higher), 0 for a grasp the stitch could not complete (``joint_limit``,
    ``path_lost``, an incomplete stitch), −1 for no grasp or a fault."""
    outcome = summary.get("outcome")
    if outcome == "completed":
        margins = summary.get("min_joint_margin_fraction") or [0.0]
        return 1.0 + float(min(margins))
    if outcome in ("joint_limit", "path_lost") or summary.get("outcome_reason") == "stitch_incomplete":
        return 0.0
    return -1.0


def run_info(summary: dict) -> dict:
    """``summary`` for an ``info``: plain JSON values (NaN as None), without the wall-clock
    figures (``wall_time_s``, ``real_time_factor``, ...), so the same seed gives the same info."""
    from drake_suture.results.files import strict

    def timeless(value):
        if isinstance(value, dict):
            return {k: timeless(v) for k, v in value.items() if "wall" not in k and k != "real_time_factor"}
        return value

    return timeless(strict(summary))


def draw_scenario(scenario, seed: int, guidance: bool = True):
    """``scenario`` (a name or a SutureScenario) with operator 0 of a study seeded ``seed``."""
    from drake_suture.scenario import SutureScenario
    from drake_suture.study import OperatorDistribution, operator_scenario, resolve_scenario

    base = scenario if isinstance(scenario, SutureScenario) else resolve_scenario(str(scenario))
    distribution = OperatorDistribution()
    return operator_scenario(base, distribution.sample(int(seed), 0), guidance, distribution.tremor_bandwidth)


def _options(env: gymnasium.Env, seed, options) -> tuple:
    options = dict(options or {})
    unknown = set(options) - {"scenario", "seed"}
    if unknown:
        raise ValueError(f"reset options are scenario and seed; got {sorted(unknown)}")
    scene_seed = options.get("seed", seed)
    if scene_seed is None:
        scene_seed = int(env.np_random.integers(0, 2**31 - 1))
    return options.get("scenario", env.default_scenario), int(scene_seed)


class ReachEnv(DrakeGymEnv):
    """``DrakeSuture-Reach-v0`` (see the module docstring): the reach on the MTM handle.

    Args:
      scenario: the default scenario (a name or a SutureScenario), ``reset``'s options override it.
      time_step: the agent's step [s] (a multiple of the 5 ms guidance period).
      shaping: the shaped term's weight (0: the verdict's reward only).
      finish_stitch: at the grasp, simulate the stitch to the run's end for the verdict.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario="exp3", time_step: float = 0.05, shaping: float = 1.0, finish_stitch: bool = True):
        size = sum(n for _, n in REACH_OBSERVATION)
        super().__init__(simulator=lambda generator: None, time_step=time_step,
                         action_space=spaces.Box(-1.0, 1.0, (6,), np.float32),
                         observation_space=spaces.Box(-np.inf, np.inf, (size,), np.float64),
                         reward=lambda system, context: 0.0, action_port_id="actions",
                         observation_port_id="observations", render_mode=None)
        self.metadata = {"render_modes": []}
        self.default_scenario = scenario
        self.shaping = float(shaping)
        self.finish_stitch = bool(finish_stitch)
        self.build = self.state = None
        self.scenario = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        gymnasium.Env.reset(self, seed=seed)
        from drake_suture import run as run_module
        from drake_suture.systems.pose_vector import PoseVector

        name, scene_seed = _options(self, seed, options)
        scenario, state, _ = run_module.prepare(draw_scenario(name, scene_seed))

        def connect(builder, suture):
            gain = builder.AddNamedSystem("action_scale", Gain(WRENCH_SCALE))
            builder.Connect(gain.get_output_port(), suture.GetInputPort("mtm.handle_wrench"))
            builder.ExportInput(gain.get_input_port(), "actions")
            mux = builder.AddNamedSystem("observation", Multiplexer([n for _, n in REACH_OBSERVATION]))
            for k, (part, _) in enumerate(REACH_OBSERVATION):
                port = suture.GetOutputPort(part)
                if part == "needle_pose_estimate":
                    pose = builder.AddNamedSystem("needle_estimate_vector", PoseVector())
                    builder.Connect(port, pose.get_input_port())
                    port = pose.get_output_port()
                builder.Connect(port, mux.get_input_port(k))
            builder.ExportOutput(mux.get_output_port(), "observations")

        self.build = run_module.build(scenario, operator=None, connect=connect)
        self.state, self.scenario = state, scenario
        self.simulator = run_module.make_simulator(self.build)
        self.simulator.set_monitor(run_module.make_monitor(self.build, state))
        self._setup()
        self._wall = time.perf_counter()
        self.action_port.FixValue(self.build.context, np.zeros(6))
        self.simulator.Initialize()
        return self._observation(), {"seed": scene_seed, "scenario": scenario.name}

    def _observation(self) -> np.ndarray:
        return np.array(self.observation_port.Eval(self.build.context), dtype=np.float64)

    def _grasped(self) -> bool:
        b = self.build
        return b.suture.GetOutputPort("grasp_command").Eval(b.suture_context)[0] > 0.5

    def step(self, action):
        from drake_suture import run as run_module
        from drake_suture.station.needle import close_gripper

        assert self.simulator is not None, "call reset() first"
        b, state = self.build, self.state
        action = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        self.action_port.FixValue(b.context, action)
        t_end = b.context.get_time() + self.time_step
        done = grasped = False
        try:
            while True:
                status = self.simulator.AdvanceTo(t_end)
                if state.pending:  # the grasp: the needle locked into the jaws, what only the outside can do
                    close_gripper(b.plant, b.plant_context, b.needle, state.pending.pop())
                    grasped = done = True
                    break
                if status.reason() == SimulatorStatus.ReturnReason.kReachedTerminationCondition:
                    done = True  # the reach's timeout (the supervisor's end) or a fault
                    break
                if b.context.get_time() >= t_end - 1e-9:
                    break
            if grasped and self.finish_stitch:  # the stitch, autonomous, to the run's end
                self.action_port.FixValue(b.context, np.zeros(6))
                while True:
                    self.simulator.AdvanceTo(self.scenario.simulated_time_bound())
                    if not state.pending:
                        break
                    close_gripper(b.plant, b.plant_context, b.needle, state.pending.pop())
        except RuntimeError as err:  # a fault stops the episode: its verdict says so
            state.aborted = {"reason": "simulation_error", "t": float(b.context.get_time()),
                             "message": f"the simulation failed ({type(err).__name__})"}
            done = True
        check = b.suture.GetOutputPort("grasp_check").Eval(b.suture_context)
        reward = -self.shaping * self.time_step * (check[0] / SHAPING_SCALES[0] + check[1] / SHAPING_SCALES[1])
        if not math.isfinite(reward):
            reward = 0.0
        info = {"grasped": grasped or self._grasped(), "t": float(b.context.get_time())}
        if done and (not grasped or self.finish_stitch):
            result = run_module.summarize(b, state, time.perf_counter() - self._wall)
            reward += verdict_reward(result.summary)
            info.update(outcome=result.summary["outcome"], outcome_reason=result.summary["outcome_reason"],
                        summary=run_info(result.summary))
        elif done:
            reward += 1.0  # grasped, the stitch not simulated: the grasp verdict alone
            info.update(outcome="grasped")
        return self._observation(), float(reward), bool(done), False, info

    def render(self):
        return None


class GraspChoiceEnv(gymnasium.Env):
    """``DrakeSuture-GraspChoice-v0`` (see the module docstring): one step, the grasp z.

    Args:
      scenario: the default scenario (a name or a SutureScenario), ``reset``'s options override it.
      reach: simulate the operator's reach to z (else the run starts grasped at z).
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario="exp3", reach: bool = True):
        self.default_scenario = scenario
        self.reach = bool(reach)
        self.action_space = spaces.Box(np.array([0.0, ALPHA_MIN]), np.array([N_STAR, ALPHA_MAX]), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (sum(n for _, n in CHOICE_OBSERVATION),), np.float64)
        self.scenario = None
        self._obs = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        from drake_suture.scenario import needle_rest_pose

        name, scene_seed = _options(self, seed, options)
        self.scenario = draw_scenario(name, scene_seed, guidance=False)
        scene = self.scenario.resolved_scene()
        X = needle_rest_pose(scene)
        q = X.rotation().ToQuaternion()
        stitch = scene.stitch
        self._obs = np.array([*X.translation(), q.w(), q.x(), q.y(), q.z(), *stitch.p_i, *stitch.p_e, *stitch.c,
                              *scene.z0], dtype=np.float64)
        return self._obs.copy(), {"seed": scene_seed, "scenario": self.scenario.name}

    def step(self, action):
        import copy

        from drake_suture.run import run_scenario

        assert self.scenario is not None, "call reset() first"
        z = np.clip(np.asarray(action, dtype=float), self.action_space.low, self.action_space.high)
        scenario = copy.deepcopy(self.scenario)
        if self.reach:
            scenario.operator.intended_grasp = [float(z[0]), float(z[1])]
        else:
            scenario.start_grasped = True
            scenario.scene.grasp = [float(z[0]), float(z[1])]
        try:
            summary = run_scenario(scenario.validate(), None, plots=False).summary
        except (RuntimeError, ValueError) as err:  # e.g. no start configuration for that grasp
            summary = {"outcome": "aborted", "outcome_reason": "error", "outcome_detail": str(err)}
        info = {"z": z.tolist(), "outcome": summary["outcome"], "outcome_reason": summary.get("outcome_reason"),
                "summary": run_info(summary)}
        return self._obs.copy(), verdict_reward(summary), True, False, info

    def render(self):
        return None


def register() -> None:
    """Registers both environments in gymnasium's registry (again: no-op)."""
    for env_id, entry in ((REACH_ID, "drake_suture.gym:ReachEnv"), (CHOICE_ID, "drake_suture.gym:GraspChoiceEnv")):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry, disable_env_checker=False)


register()

__all__ = ["CHOICE_ID", "CHOICE_OBSERVATION", "GraspChoiceEnv", "REACH_ID", "REACH_OBSERVATION", "ReachEnv",
           "WRENCH_SCALE", "draw_scenario", "register", "verdict_reward"]
