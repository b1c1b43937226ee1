"""Stable-Baselines3 on edirl's gymnasium environments: SB3's own environment checker on every task, SB3's vector
environment over a design, and PPO learning on a Hopper design (a real check: the return must rise well above the
untrained policy's).

SB3 needs torch (several GB of wheels), so the ordinary venv of ``scripts/test-python.sh`` does not have it and
these tests skip there; ``scripts/test-sb3.sh`` builds a venv with SB3 and sets ``EDIRL_SB3_REQUIRED=1``, which
turns a missing SB3 into a failure instead of a skip.
"""

import os

import gymnasium as gym
import pytest

import edirl  # noqa: F401  (registers edirl/...)
from edirl.envs import ENV_IDS

if os.environ.get("EDIRL_SB3_REQUIRED") == "1":
    import stable_baselines3  # noqa: F401
else:
    pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402

torch.set_num_threads(1)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_sb3_env_checker_passes(env_id):
    check_env(gym.make(env_id).unwrapped, warn=True)


def test_sb3_vector_env_over_a_design():
    # make_vec_env asks for render_mode "rgb_array" by default: accepted with a warning (nothing renders).
    with pytest.warns(UserWarning, match="do not render"):
        venv = make_vec_env("edirl/Hopper-v5", n_envs=2, seed=0, env_kwargs={"design": "test:21"})
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(512)
    assert model.num_timesteps == 512


@pytest.mark.parametrize("seed", [0, 1])
def test_sb3_ppo_learns_on_a_hopper_design(seed):
    # Measured (SB3 2.9.2, torch 2.15): a deterministic return of ~80 before and ~217 after 4,096 steps, for both
    # seeds, ~7 s each. Requiring 1.5x leaves room for other library versions and still fails if the design's
    # physics, the reward or the termination were wrong for SB3 (a policy that cannot learn stays near 80).
    def make():
        return gym.make("edirl/Hopper-v5", design="demo:3")

    model = PPO("MlpPolicy", make(), n_steps=1024, batch_size=64, seed=seed, device="cpu")
    before, _ = evaluate_policy(model, make(), n_eval_episodes=5, deterministic=True)
    model.learn(4096)
    after, _ = evaluate_policy(model, make(), n_eval_episodes=5, deterministic=True)
    assert after > 1.5 * before, (before, after)
