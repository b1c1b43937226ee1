"""The vectorised environment: the same numbers as single copies, NEXT_STEP autoreset, independence of the
thread count, gymnasium's make_vec, and bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import edirl
from edirl.envs import EdirlVectorEnv


def test_make_vec_builds_the_rust_vector_env_with_batched_spaces():
    env = gym.make_vec("edirl/Hopper-v5", num_envs=3, design="demo:2")
    assert isinstance(env, EdirlVectorEnv) and env.num_envs == 3
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert env.observation_space.shape == (3, 11) and env.action_space.shape == (3, 3)
    assert env.designs == ["demo:2"] * 3
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 11) and obs.dtype == np.float64
    assert obs in env.observation_space


def test_copies_step_like_single_environments_with_their_designs_and_seeds():
    designs = ["base", "demo:1", "test:20"]
    venv = EdirlVectorEnv("hopper", design=designs, max_episode_steps=1000)
    singles = [edirl.TaskEnv("hopper", d) for d in designs]
    obs, _ = venv.reset(seed=10)
    for i, s in enumerate(singles):
        assert np.array_equal(obs[i], s.reset(10 + i))
    rng = np.random.default_rng(0)
    alive = [True] * 3
    for _ in range(60):
        a = rng.uniform(-1, 1, (3, 3))
        obs, rew, term, trunc, info = venv.step(a)
        for i, s in enumerate(singles):
            if not alive[i]:
                continue
            o, r, te, tr, inf = s.step(a[i])
            assert np.array_equal(obs[i], o) and rew[i] == r and term[i] == te and trunc[i] == tr
            assert info["_reward_ctrl"][i] and info["reward_ctrl"][i] == inf["reward_ctrl"]
            alive[i] = not (te or tr)


def test_next_step_autoreset():
    venv = EdirlVectorEnv("swimmer", num_envs=2, max_episode_steps=4)
    venv.reset(seed=0)
    a = np.zeros((2, 2))
    for t in range(4):
        obs, rew, term, trunc, info = venv.step(a)
    assert list(trunc) == [True, True] and not term.any()
    last = obs.copy()
    obs, rew, term, trunc, info = venv.step(np.ones((2, 2)))  # ignored: the copies reset
    assert list(rew) == [0.0, 0.0] and not term.any() and not trunc.any()
    assert not info["_x_velocity"].any()
    assert not np.array_equal(obs, last)
    # the reset observation is a fresh episode's: Swimmer starts within ±0.1 of rest
    assert np.all(np.abs(obs) <= 0.1)
    obs2, rew2, *_ = venv.step(a)
    assert np.all(rew2 != 0.0)
    # the later episodes' seeds are drawn from the first: a second run repeats them
    again = EdirlVectorEnv("swimmer", num_envs=2, max_episode_steps=4)
    again.reset(seed=0)
    for _ in range(5):
        o = again.step(a)[0]
    assert np.array_equal(o, obs)


def test_terminated_copies_reset_while_others_go_on():
    venv = EdirlVectorEnv("hopper", num_envs=2)
    venv.reset(seed=0)
    push = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    for t in range(300):
        _, _, term, _, _ = venv.step(push)
        if term[0]:
            break
    assert term[0] and not term[1]
    _, rew, term, _, info = venv.step(push)
    assert rew[0] == 0.0 and rew[1] != 0.0
    assert list(info["_reward_survive"]) == [False, True]


def test_results_do_not_depend_on_parallel_stepping():
    designs = ["base", "demo:3", "test:1", "test:5", "demo:7"]
    runs = []
    for parallel in (True, False):
        venv = EdirlVectorEnv("ant", design=designs, max_episode_steps=20, parallel=parallel)
        rng = np.random.default_rng(3)
        out = [venv.reset(seed=4)[0]]
        for _ in range(45):
            o, r, te, tr, _ = venv.step(rng.uniform(-1, 1, (5, 8)))
            out += [o, r, te, tr]
        runs.append(out)
    assert all(np.array_equal(x, y) for x, y in zip(*runs))


def test_reset_seeds_and_spaces_of_mixed_designs():
    venv = EdirlVectorEnv("hopper", design=["demo:1", "demo:1"])
    a = venv.reset(seed=[5, 9])[0]
    b = venv.reset(seed=5)[0]
    assert np.array_equal(a[0], b[0]) and not np.array_equal(a[1], b[1])
    venv.reset()
    maze = EdirlVectorEnv("maze", num_envs=2)
    assert maze.single_observation_space.shape == (5,)
    assert np.all(maze.single_action_space.low == -1)


@pytest.mark.parametrize(
    "actions, match",
    [
        (np.zeros((2, 2)), r"actions: expected shape \(3, 3\), got \[2, 2\]"),
        (np.zeros(9), r"actions: expected shape \(3, 3\), got \[9\]"),
        (np.array([[0.0] * 3, [0.0, np.nan, 0.0], [0.0] * 3]), r"actions\[1\]\[1\]: NaN is not finite"),
        ("x", r"actions: cannot be read"),
    ],
)
def test_bad_actions_raise_value_error(actions, match):
    venv = EdirlVectorEnv("hopper", num_envs=3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        venv.step(actions)


def test_bad_arguments_raise_value_error():
    with pytest.raises(ValueError, match=r"num_envs: 3, but designs lists 2 designs"):
        EdirlVectorEnv("hopper", num_envs=3, design=["base", "demo:1"])
    with pytest.raises(ValueError, match=r"designs\[1\]: design: \"demo:99\": no design"):
        EdirlVectorEnv("hopper", design=["base", "demo:99"])
    with pytest.raises(ValueError, match=r"num_envs: expected a positive int"):
        EdirlVectorEnv("hopper", num_envs=0)
    with pytest.raises(ValueError, match=r"max_episode_steps: must be positive"):
        EdirlVectorEnv("hopper", num_envs=1, max_episode_steps=0)
    venv = EdirlVectorEnv("hopper", num_envs=2)
    with pytest.raises(ValueError, match=r"seed: expected 2 seeds, got 3"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match=r"seed\[0\]: expected a non-negative int"):
        venv.reset(seed=[-1, 2])


def test_same_numbers_as_gymnasiums_sync_vector_env_of_single_copies():
    ours = gym.make_vec("edirl/Walker2d-v5", num_envs=3, design="test:2")
    sync = gym.make_vec("edirl/Walker2d-v5", num_envs=3, design="test:2", vectorization_mode="sync")
    assert np.array_equal(ours.reset(seed=8)[0], sync.reset(seed=8)[0])
    rng = np.random.default_rng(2)
    for _ in range(15):  # within the first episodes (later ones draw their seeds differently)
        a = rng.uniform(-1, 1, (3, 6)).astype(np.float32)
        o1, r1, te1, tr1, _ = ours.step(a)
        o2, r2, te2, tr2, _ = sync.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
        assert np.array_equal(te1, te2) and np.array_equal(tr1, tr2)
        if te1.any():
            break
