"""End to end with the Rust command line: demonstrations written by `edirl expert rollouts` read back through
`edirl.read_trajectories`, and a reward learned by a tiny `edirl airl train` on them evaluated by
`edirl.LearnedReward` as an independent numpy forward pass of the same file computes it.

Needs an `edirl` binary built with `--features mujoco` in EDIRL_BIN (scripts/test.sh passes the one its cargo
tests built); skipped otherwise."""

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

import edirl

BIN = os.environ.get("EDIRL_BIN")
pytestmark = pytest.mark.skipif(not BIN or not pathlib.Path(BIN).is_file(), reason="EDIRL_BIN is not set")


def run(*args):
    out = subprocess.run([BIN, "--quiet", *args], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, f"edirl {' '.join(args)}: {out.stderr}"


def numpy_reward(record, obs):
    x = (obs.astype(np.float32).astype(np.float64) - np.array(record["input"]["mean"])) * np.array(
        record["input"]["inv_std"])
    act = {"Tanh": np.tanh, "Relu": lambda z: np.maximum(z, 0.0), "Identity": lambda z: z}
    total = np.zeros(len(obs))
    for snap in record["snapshots"]:
        sizes, params, h, k = snap["sizes"], np.array(snap["params"], dtype=np.float64), x, 0
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            w, bias = params[k:k + a * b].reshape(a, b), params[k + a * b:k + a * b + b]
            k += a * b + b
            h = h @ w + bias
            if i + 2 < len(sizes):
                h = act[snap["activation"]](h)
        total += h[:, 0]
    return total / len(record["snapshots"])


def test_rust_demonstrations_and_learned_reward_from_python(tmp_path):
    ppo = tmp_path / "ppo.json"
    ppo.write_text(json.dumps({"n_steps": 500, "batch_size": 250, "n_epochs": 1}))
    run("expert", "train", "--task", "maze", "--design", "base", "--steps", "1000", "--config", str(ppo),
        "--out", str(tmp_path / "expert"))
    demos = tmp_path / "demos.jsonl"
    run("expert", "rollouts", "--policy", str(tmp_path / "expert" / "policy.json"), "--task", "maze",
        "--design", "base", "-n", "2", "--out", str(demos))
    trajs = edirl.read_trajectories(demos)
    assert len(trajs) == 2 and trajs[0]["obs"].shape[1] == 5 and trajs[0]["acts"].shape[1] == 2

    airl = tmp_path / "airl.json"
    airl.write_text(json.dumps({"iterations": 2, "disc_batch": 64, "disc_steps": 2,
                                "ppo": {"n_steps": 300, "batch_size": 150, "n_epochs": 1}}))
    run("airl", "train", "--task", "maze", "--demos", str(demos), "--config", str(airl), "--out",
        str(tmp_path / "airl"))
    path = tmp_path / "airl" / "reward.json"
    reward = edirl.LearnedReward.load(path)
    assert reward.obs_dim == 5 and reward.task == "maze"
    # It records how it was trained: the config given, over the maze preset.
    assert reward.config["iterations"] == 2 and reward.config["disc_steps"] == 2, reward.config
    assert reward.config["ppo"]["n_steps"] == 300 and reward.config["reward_mode"] == "paper", reward.config
    obs = np.concatenate([t["obs"] for t in trajs]).astype(np.float64)
    r = reward(obs)
    np.testing.assert_allclose(r, numpy_reward(json.loads(path.read_text()), obs), rtol=1e-4, atol=1e-5)
    assert np.ptp(r) > 0  # a learned function of the state, not a constant
