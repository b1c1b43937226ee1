"""The continuous IRL side from Python: a learned reward (reward.json) as a callable on observation arrays, and
trajectories (JSON Lines) as numpy arrays (and imitation's types when imitation is installed)."""

import json

import numpy as np
import pytest

import edirl
from edirl.trajectories import to_imitation


def write_reward(path, sizes, activation, n_snapshots, seed=0):
    """A reward.json in the Rust side's layout (edirl_airl::LearnedReward, edirl_learn::Mlp): per layer the
    weight [n_in, n_out] row-major, then the bias. Returns the parameters for the numpy oracle."""
    rng = np.random.default_rng(seed)
    d = sizes[0]
    mean = rng.normal(size=d).astype(np.float32)
    inv_std = rng.uniform(0.5, 2.0, size=d).astype(np.float32)
    snaps = []
    for _ in range(n_snapshots):
        layers = [(rng.normal(scale=0.7, size=(a, b)).astype(np.float32), rng.normal(size=b).astype(np.float32))
                  for a, b in zip(sizes[:-1], sizes[1:])]
        snaps.append(layers)
    record = {
        "task": "hopper",
        "designs": ["demo:0", "demo:3"],
        "method": "airl-me",
        "input": {"mean": mean.tolist(), "inv_std": inv_std.tolist()},
        "snapshots": [
            {"sizes": sizes, "activation": activation,
             "params": [float(x) for w, b in layers for x in np.concatenate([w.ravel(), b])]}
            for layers in snaps
        ],
    }
    path.write_text(json.dumps(record))
    return mean, inv_std, snaps


def oracle(obs, mean, inv_std, snaps, activation):
    act = {"Tanh": np.tanh, "Relu": lambda z: np.maximum(z, 0.0), "Identity": lambda z: z}[activation]
    x = (obs.astype(np.float32).astype(np.float64) - mean) * inv_std
    out = np.zeros(len(obs))
    for layers in snaps:
        h = x
        for i, (w, b) in enumerate(layers):
            h = h @ w.astype(np.float64) + b
            if i + 1 < len(layers):
                h = act(h)
        out += h[:, 0]
    return out / len(snaps)


@pytest.mark.parametrize("activation", ["Tanh", "Relu"])
def test_learned_reward_is_the_mean_of_its_snapshots(tmp_path, activation):
    path = tmp_path / "reward.json"
    params = write_reward(path, [11, 16, 16, 1], activation, 3)
    reward = edirl.LearnedReward.load(path)
    assert (reward.obs_dim, reward.task, reward.method, reward.n_snapshots) == (11, "hopper", "airl-me", 3)
    assert reward.designs == ["demo:0", "demo:3"]
    assert reward.config is None  # a file without the settings (written by hand, or before they were kept)
    obs = np.random.default_rng(1).normal(size=(64, 11))
    r = reward(obs)
    assert r.shape == (64,) and r.dtype == np.float64
    # float32 arithmetic (and a rational tanh within 1e-6) against a float64 oracle
    np.testing.assert_allclose(r, oracle(obs, *params, activation), rtol=1e-4, atol=1e-4)
    # rows are independent: one row alone gives the same number
    assert reward(obs[5:6])[0] == r[5]


def test_learned_reward_on_observations_of_the_environment(tmp_path):
    path = tmp_path / "reward.json"
    write_reward(path, [11, 8, 1], "Tanh", 1)
    reward = edirl.LearnedReward.load(path)
    env = edirl.TaskEnv("hopper", "demo:3")
    obs = np.stack([env.reset(s) for s in range(5)])
    assert np.all(np.isfinite(reward(obs)))


def test_learned_reward_wrapper_pays_the_reward_of_the_state_before_the_step(tmp_path):
    import gymnasium as gym
    from edirl.envs import LearnedRewardWrapper

    path = tmp_path / "reward.json"
    write_reward(path, [11, 8, 1], "Tanh", 2)
    reward = edirl.LearnedReward.load(path)
    env = LearnedRewardWrapper(gym.make("edirl/Hopper-v5", design="demo:3"), reward)
    plain = gym.make("edirl/Hopper-v5", design="demo:3")
    obs, _ = env.reset(seed=0)
    plain.reset(seed=0)
    for _ in range(5):
        a = np.full(3, 0.3)
        nxt, r, _, _, info = env.step(a)
        _, true_r, *_ = plain.step(a)
        assert r == reward(obs[None, :])[0] and info["true_reward"] == true_r
        obs = nxt
    with pytest.raises(ValueError, match="learned on 11 observations"):
        LearnedRewardWrapper(gym.make("edirl/Swimmer-v5"), reward)


def test_learned_reward_errors(tmp_path):
    path = tmp_path / "reward.json"
    write_reward(path, [11, 8, 1], "Tanh", 2)
    reward = edirl.LearnedReward.load(path)
    with pytest.raises(ValueError, match=r"obs: expected shape \(n, 11\), got \[11\]"):
        reward(np.zeros(11))
    with pytest.raises(ValueError, match=r"obs: expected shape \(n, 11\), got \[2, 5\]"):
        reward(np.zeros((2, 5)))
    bad = np.zeros((3, 11))
    bad[2, 4] = np.nan
    with pytest.raises(ValueError, match=r"obs\[2\]\[4\]: NaN is not finite"):
        reward(bad)
    with pytest.raises(ValueError, match="cannot be read"):
        reward([["a"] * 11])
    with pytest.raises(ValueError, match="missing.json"):
        edirl.LearnedReward.load(tmp_path / "missing.json")
    record = json.loads(path.read_text())
    record["snapshots"][1]["sizes"] = [5, 8, 1]
    record["snapshots"][1]["params"] = [0.0] * (5 * 8 + 8 + 8 + 1)
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match=r"snapshots\[1\]"):
        edirl.LearnedReward.load(path)


def episode(env, seed, steps):
    obs = [env.reset(seed)]
    acts, rews = [], []
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        a = rng.uniform(-1, 1, env.action_dim).astype(np.float32)
        o, r, *_ = env.step(a)
        obs.append(o)
        acts.append(a)
        rews.append(r)
    return {"task": "swimmer", "design": "demo:1", "obs": np.array(obs, dtype=np.float32).tolist(),
            "acts": np.array(acts).tolist(), "rewards": rews, "terminated": False, "return": float(sum(rews))}


def test_trajectories_read_into_numpy_arrays(tmp_path):
    env = edirl.TaskEnv("swimmer", "demo:1")
    eps = [episode(env, s, 7 + s) for s in range(2)]
    path = tmp_path / "demos.jsonl"
    path.write_text("\n".join(json.dumps(e) for e in eps) + "\n\n")
    trajs = edirl.read_trajectories(path)
    assert len(trajs) == 2
    for t, e in zip(trajs, eps):
        assert t["obs"].shape == (len(e["acts"]) + 1, 8) and t["obs"].dtype == np.float32
        assert t["acts"].shape == (len(e["acts"]), 2) and t["acts"].dtype == np.float32
        assert np.array_equal(t["obs"], np.array(e["obs"], dtype=np.float32))
        assert np.array_equal(t["rewards"], np.array(e["rewards"]))
        assert (t["task"], t["design"], t["terminated"]) == ("swimmer", "demo:1", False)
        assert t["return"] == pytest.approx(sum(e["rewards"]))


def test_trajectory_errors_name_the_line_and_field(tmp_path):
    env = edirl.TaskEnv("swimmer")
    e = episode(env, 0, 3)
    e["obs"] = e["obs"][:-1]
    path = tmp_path / "bad.jsonl"
    path.write_text(json.dumps(episode(env, 1, 3)) + "\n" + json.dumps(e) + "\n")
    with pytest.raises(ValueError, match=r"bad.jsonl: line 2: obs: 3 rows for 3 actions"):
        edirl.read_trajectories(path)
    path.write_text("{not json\n")
    with pytest.raises(ValueError, match=r"line 1"):
        edirl.read_trajectories(path)


def test_to_imitation_trajectories(tmp_path):
    pytest.importorskip("imitation", reason="imitation (optional, pulls in torch) is not installed")
    from imitation.data.types import TrajectoryWithRew

    env = edirl.TaskEnv("swimmer")
    path = tmp_path / "demos.jsonl"
    path.write_text(json.dumps(episode(env, 0, 5)) + "\n")
    (t,) = to_imitation(edirl.read_trajectories(path))
    assert isinstance(t, TrajectoryWithRew) and len(t) == 5 and t.obs.shape == (6, 8)
