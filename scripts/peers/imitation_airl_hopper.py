"""Peer timing: imitation's AIRL on Hopper with the settings of docs/benchmarks.md's AIRL speed row.

Run in a venv with `pip install imitation "gymnasium[mujoco]"` (imitation 1.0.1 pins gymnasium 0.29.1 and SB3 2.2.1):
    python scripts/peers/imitation_airl_hopper.py [TOTAL_STEPS]
Prints environment steps per second of `AIRL.train` (SB3 PPO generator n_steps 2048, batch 64, 10 epochs, [64, 64];
BasicShapedRewardNet with RunningNorm; demo batch 2048; 16 discriminator updates per round; one torch thread).
Demonstrations are ~5,000 steps of an untrained policy: their content does not change the cost of a round.
"""
import sys
import time

import numpy as np
import torch

torch.set_num_threads(1)

from imitation.algorithms.adversarial.airl import AIRL
from imitation.data import rollout
from imitation.data.wrappers import RolloutInfoWrapper
from imitation.rewards.reward_nets import BasicShapedRewardNet
from imitation.util.networks import RunningNorm
from imitation.util.util import make_vec_env
from stable_baselines3 import PPO
from stable_baselines3.ppo import MlpPolicy

total = int(sys.argv[1]) if len(sys.argv) > 1 else 20_480
rng = np.random.default_rng(0)
venv = make_vec_env("Hopper-v4", rng=rng, n_envs=1, post_wrappers=[lambda e, _: RolloutInfoWrapper(e)])
learner = PPO(env=venv, policy=MlpPolicy, n_steps=2048, batch_size=64, n_epochs=10,
              policy_kwargs=dict(net_arch=[64, 64]), seed=0)
demos = rollout.rollout(learner, venv, rollout.make_sample_until(min_timesteps=5000), rng=rng)
reward_net = BasicShapedRewardNet(venv.observation_space, venv.action_space, normalize_input_layer=RunningNorm)
trainer = AIRL(demonstrations=demos, demo_batch_size=2048, gen_replay_buffer_capacity=2048,
               n_disc_updates_per_round=16, venv=venv, gen_algo=learner, reward_net=reward_net,
               allow_variable_horizon=True)
t0 = time.time()
trainer.train(total)
dt = time.time() - t0
print(f"imitation AIRL Hopper-v4: {total} env steps in {dt:.1f} s = {total / dt:.0f} env steps/s")
