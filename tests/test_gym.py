"""The gymnasium environments: registered, gymnasium's env checker, the same seed gives the
same observations, a vector of two in subprocesses, the verdict's reward."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from drake_suture import gym as suture_gym  # noqa: E402
from drake_suture.scenario import LoadScenario  # noqa: E402


def _short(timeout: float = 0.3):
    """exp3 with a short reach: an episode of a few steps that ends in the reach's timeout."""
    return LoadScenario(scenario_name="exp3", scenario_text=f"reach_timeout: {timeout}")


def test_both_pass_gymnasiums_env_checker():
    check_env(gymnasium.make(suture_gym.REACH_ID).unwrapped, skip_render_check=True)
    check_env(gymnasium.make(suture_gym.CHOICE_ID, scenario=_short()).unwrapped, skip_render_check=True)


def test_make_by_module_path_registers_on_import():
    env = gymnasium.make("drake_suture.gym:DrakeSuture-Reach-v0", scenario=_short())
    assert env.observation_space.shape == (sum(n for _, n in suture_gym.REACH_OBSERVATION),)
    assert env.action_space.shape == (6,)


def test_the_same_seed_gives_the_same_observations():
    env = gymnasium.make(suture_gym.REACH_ID, scenario=_short())
    actions = np.random.default_rng(0).uniform(-1, 1, (4, 6)).astype(np.float32)

    def episode(options):
        obs = [env.reset(options=options)[0]]
        obs += [env.step(a)[0] for a in actions]
        return np.array(obs)

    a, b = episode({"seed": 7}), episode({"seed": 7})
    np.testing.assert_array_equal(a, b)
    c = episode({"seed": 8})  # another scene: the reach starts elsewhere
    assert not np.array_equal(a[0], c[0])


def test_a_zero_action_is_a_released_handle_the_guidance_does_not_carry():
    """An agent that applies no wrench holds nothing: the guidance moves the handle with nobody
    resisting it, hands-off is read from the force observer, the guidance fades out and the
    episode ends without a grasp, naming the let-go."""
    env = gymnasium.make(suture_gym.REACH_ID)
    env.reset(options={"scenario": "exp3", "seed": 0})  # (a scene draw whose zero-action reach completes)
    shaped = 0.0
    for _ in range(2000):
        obs, reward, terminated, truncated, info = env.step(np.zeros(6, np.float32))
        if terminated or truncated:
            break
        shaped += reward
    assert terminated and not info["grasped"] and info["outcome"] == "no_grasp"
    assert info["summary"]["outcome_reason"] == "operator_let_go", info["summary"]["outcome_detail"]
    assert shaped < 0  # the shaped term: the jaws' distance to the manifold
    assert reward < -1.0  # the verdict's penalty, and the last shaped term


def test_the_reach_timeout_ends_the_episode_without_a_grasp():
    env = gymnasium.make(suture_gym.REACH_ID, scenario=_short(0.2))
    env.reset(seed=1)
    steps = 0
    while True:
        _, reward, terminated, _, info = env.step(np.zeros(6, np.float32))
        steps += 1
        if terminated:
            break
    assert steps <= 5 and info["outcome"] == "no_grasp" and not info["grasped"] and reward < -1.0


def test_two_environments_in_subprocesses():
    envs = gymnasium.vector.AsyncVectorEnv([lambda: gymnasium.make(suture_gym.REACH_ID, scenario=_short())] * 2)
    try:
        obs, _ = envs.reset(seed=[5, 5])
        np.testing.assert_array_equal(obs[0], obs[1])
        obs, rewards, terminated, truncated, _ = envs.step(np.zeros((2, 6), np.float32))
        assert obs.shape == (2, 36) and rewards.shape == (2,) and np.all(np.isfinite(obs))
    finally:
        envs.close()


def test_grasp_choice_rewards_the_verdict():
    assert suture_gym.verdict_reward({"outcome": "completed", "min_joint_margin_fraction": [0.3, 0.1]}) == 1.1
    assert suture_gym.verdict_reward({"outcome": "joint_limit"}) == 0.0
    assert suture_gym.verdict_reward({"outcome": "no_grasp"}) == -1.0
    env = gymnasium.make(suture_gym.CHOICE_ID, scenario=_short())
    obs, _ = env.reset(seed=2)
    obs2, reward, terminated, _, info = env.step(np.array([0.5, 0.0]))
    assert terminated and np.array_equal(obs, obs2)
    assert info["outcome"] == "no_grasp" and reward == -1.0  # 0.3 s is too short a reach
