"""The continuous tasks as gymnasium environments: registration, gymnasium's checker on every task and design
kind, seeding, designs, reward components, bad input, and a step-by-step comparison with gymnasium's own MuJoCo
environments (same library version) where those are installed."""

import json
import pathlib
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import edirl
from edirl.envs import ENV_IDS, EdirlEnv

SETS = pathlib.Path(__file__).resolve().parents[2] / "mujoco" / "assets" / "env-sets"
FOLDER = {"hopper": "hopper", "halfcheetah": "halfcheetah", "swimmer": "swimmer", "ant": "ant",
          "walker2d": "walker", "maze": "maze"}
DIMS = {"hopper": (11, 3), "halfcheetah": (17, 6), "swimmer": (8, 2), "ant": (105, 8), "walker2d": (17, 6),
        "maze": (5, 2)}


def design_set(task, name):
    return json.loads((SETS / FOLDER[task] / f"{name}.json").read_text())


def first_enabled(task, name):
    return next(k for k, d in design_set(task, name).items() if not d.get("disabled"))


def custom_design(task):
    """A dict design: the first test design of the set, as given in the file."""
    return dict(next(iter(design_set(task, "test").values())))


def designs_of(task):
    return ["base", f"demo:{first_enabled(task, 'demo')}", f"test:{first_enabled(task, 'test')}",
            custom_design(task)]


CASES = [(env_id, task, d) for env_id, (task, _) in ENV_IDS.items() for d in designs_of(task)]


def case_id(case):
    env_id, _, d = case
    return f"{env_id}-{d if isinstance(d, str) else 'dict'}"


def test_every_task_is_registered_with_its_time_limit_and_spaces():
    for env_id, (task, steps) in ENV_IDS.items():
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == steps
        env = gym.make(env_id)
        assert isinstance(env.unwrapped, EdirlEnv)
        od, ad = DIMS[task]
        assert env.observation_space.shape == (od,) and env.observation_space.dtype == np.float64
        assert env.action_space.shape == (ad,) and env.action_space.dtype == np.float32
        assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)


@pytest.mark.parametrize("case", CASES, ids=[case_id(c) for c in CASES])
def test_gymnasium_env_checker_passes(case):
    env_id, _, design = case
    env = gym.make(env_id, design=design)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    # The unbounded observation Box draws the same two warnings for gymnasium's own MuJoCo environments.
    warned = [str(w.message) for w in caught if "observation space m" not in str(w.message)]
    assert not warned, "the checker warned"


def test_reset_seed_is_the_rust_seed_and_reset_without_seed_is_reproducible():
    env = gym.make("edirl/Hopper-v5")
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    assert np.array_equal(a, b)
    assert np.array_equal(a, edirl.TaskEnv("hopper").reset(3))
    assert not np.array_equal(a, env.reset(seed=4)[0])
    env.reset(seed=11)
    c = [env.reset()[0] for _ in range(2)]
    env.reset(seed=11)
    d = [env.reset()[0] for _ in range(2)]
    assert all(np.array_equal(x, y) for x, y in zip(c, d))
    assert not np.array_equal(c[0], c[1])


def rollout(env, seed, n, rng_seed=0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(rng_seed)
    out = [obs]
    for _ in range(n):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        out.append(np.append(obs, r))
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("task", list(DIMS))
def test_a_dict_design_equals_the_published_one_and_designs_change_the_physics(task):
    env_id = next(i for i, (t, _) in ENV_IDS.items() if t == task)
    key = next(iter(design_set(task, "test")))
    published = rollout(gym.make(env_id, design=f"test:{key}"), 0, 30)
    as_dict = rollout(gym.make(env_id, design=custom_design(task)), 0, 30)
    # The maze's walls stay far from a ball that moves for 30 random steps; a disabled design shows the change.
    other = {"params_id": 0, "disabled": True} if task == "maze" else "base"
    base = rollout(gym.make(env_id, design=other), 0, 30)
    assert len(published) == len(as_dict) and all(np.array_equal(x, y) for x, y in zip(published, as_dict))
    assert not all(np.array_equal(x, y) for x, y in zip(published, base))


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_reward_components_in_info_add_up_to_the_reward(env_id):
    env = gym.make(env_id, design="test:" + first_enabled(ENV_IDS[env_id][0], "test"))
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(40):
        _, r, term, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        parts = [v for k, v in info.items() if k.startswith("reward_")]
        assert len(parts) >= 2
        assert abs(sum(parts) - r) <= 1e-12 * max(1.0, abs(r))
        assert "x_velocity" in info and "x_position" in info
        if term:
            break


def test_time_limits_truncate_as_registered():
    env = gym.make("edirl/PointMaze-v0")
    env.reset(seed=0)
    steps = 0
    while True:
        steps += 1
        _, _, term, trunc, _ = env.step(np.zeros(2))
        assert not term
        if trunc:
            break
    assert steps == 250
    env = gym.make("edirl/Hopper-v5", terminate_when_unhealthy=False, max_episode_steps=30)
    env.reset(seed=0)
    ends = [env.step(np.ones(3))[2:4] for _ in range(30)]
    assert ends[-1] == (False, True) and not any(t for t, _ in ends)


def test_terminate_when_unhealthy_ends_a_falling_hopper():
    env = gym.make("edirl/Hopper-v5")
    env.reset(seed=0)
    for t in range(1000):
        _, _, term, _, info = env.step(np.ones(3))
        if term:
            assert info["reward_survive"] == 0.0
            break
    assert term and t < 200


@pytest.mark.parametrize(
    "design, match",
    [
        ("demo:99", r"design: \"demo:99\": no design \"99\" in hopper/demo.json \(keys: 0, 1,"),
        ("nope", r"design: expected \"base\""),
        ("train:1", r"design: expected \"base\""),
        ({"mass_99": 1.0}, r"design\.mass_99:"),
        ({"gravity": "strong"}, r"design\.gravity:"),
        ({"mass_02": -1.0}, r"design\.mass_02: .*positive"),
        ({"gravity": float("nan")}, r"design\.gravity: must be a finite number"),
        ({"mass_02": float("inf")}, r"design\.mass_02: must be a finite number"),
        ({"gravity": -9.81, "friction": {"x": float("-inf")}}, r"design\.friction: must be a finite number"),
        (3, r"design: expected a str"),
    ],
)
def test_bad_designs_raise_value_error_naming_the_field(design, match):
    with pytest.raises(ValueError, match=match):
        gym.make("edirl/Hopper-v5", design=design)


def test_bad_maze_design_and_bad_task():
    with pytest.raises(ValueError, match=r"design\.wall_1_x1: missing"):
        gym.make("edirl/PointMaze-v0", design={"params_id": 1, "wall_1": True})
    with pytest.raises(ValueError, match=r"design\.colour: unknown field"):
        gym.make("edirl/PointMaze-v0", design={"params_id": 1, "colour": 3})
    with pytest.raises(ValueError, match=r'^task: unknown task "pogo"'):
        edirl.TaskEnv("pogo")
    with pytest.raises(ValueError, match="render_mode"):
        gym.make("edirl/Hopper-v5", render_mode="human")


@pytest.mark.parametrize(
    "action, match",
    [
        (np.zeros(2), r"action: expected 3 values, got 2"),
        (np.zeros((1, 3)), r"action: expected shape \(3,\), got \[1, 3\]"),
        (np.array([0.0, np.nan, 0.0]), r"action\[1\]: NaN is not finite"),
        (np.array([np.inf, 0.0, 0.0], dtype=np.float32), r"action\[0\]: inf is not finite"),
        ([0.1, 0.2], r"action: expected 3 values, got 2"),
        ("abc", r"action: cannot be read as an array of numbers"),
        (np.zeros(6)[::2] + np.array([0.0, np.nan, 0.0]), r"action\[1\]"),
    ],
)
def test_bad_actions_raise_value_error(action, match):
    env = gym.make("edirl/Hopper-v5", disable_env_checker=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    env.step(np.zeros(3))  # still usable


def test_actions_of_any_float_layout_step_alike():
    env = EdirlEnv("hopper")
    ref = EdirlEnv("hopper")
    env.reset(seed=2)
    ref.reset(seed=2)
    a = np.array([0.5, -0.25, 0.125])
    for variant in (a.astype(np.float32), list(a), np.ascontiguousarray(np.stack([a, a])[:, 0:3][0]),
                    np.repeat(a, 2)[::2]):
        o1 = env.step(variant)[0]
        o2 = ref.step(a)[0]
        assert np.array_equal(o1, o2)


def test_set_state_round_trips_and_checks_lengths():
    env = EdirlEnv("walker2d")
    env.reset(seed=0)
    q, v = env.qpos + 0.01, env.qvel - 0.02
    env.set_state(q, v)
    assert np.array_equal(env.qpos, q) and np.array_equal(env.qvel, v)
    obs, _ = env.reset(seed=0, options={"qpos": q, "qvel": v})
    assert np.array_equal(obs[:8], q[1:])
    with pytest.raises(ValueError, match=r"qpos: expected 9 values, got 3"):
        env.set_state(np.zeros(3), v)
    with pytest.raises(ValueError, match=r"qvel\[0\]: nan is not finite|qvel\[0\]: NaN is not finite"):
        env.set_state(q, np.full(9, np.nan))
    with pytest.raises(ValueError, match=r"options: unknown key 'qacc'"):
        env.reset(options={"qacc": 1})
    with pytest.raises(ValueError, match=r"seed: expected a non-negative int"):
        env.reset(seed=-1)


def _gymnasium_mujoco(gym_id):
    mujoco = pytest.importorskip("mujoco")
    if mujoco.__version__ != "3.17.0":
        pytest.skip(f"gymnasium's MuJoCo environments need mujoco 3.17.0 here for a bitwise comparison, "
                    f"found {mujoco.__version__}")
    try:
        return gym.make(gym_id)
    except (ImportError, gym.error.DependencyNotInstalled) as e:  # gymnasium[mujoco] also needs imageio
        pytest.skip(f"gymnasium's {gym_id} is not available ({e}); pip install 'gymnasium[mujoco]'")


GYM_IDS = ["Hopper-v5", "HalfCheetah-v5", "Swimmer-v5", "Ant-v5", "Walker2d-v5"]


@pytest.mark.parametrize("gym_id", GYM_IDS)
def test_steps_like_gymnasiums_own_environment(gym_id):
    """From the same qpos/qvel and the same actions, observations, rewards, reward components and termination
    agree with gymnasium's MuJoCo environment (mujoco 3.17.0): bitwise, rewards within 1e-12. The actions are
    float64: gymnasium computes the control cost in the action's own dtype, edirl in float64 whatever it gets,
    so with float32 actions the rewards differ by float32 rounding (~1e-8) while the physics stays bitwise."""
    theirs = _gymnasium_mujoco(gym_id)
    ours = gym.make("edirl/" + gym_id)
    ours_obs, _ = ours.reset(seed=5)
    theirs.reset(seed=0)
    theirs.unwrapped.set_state(ours.unwrapped.qpos, ours.unwrapped.qvel)
    assert np.array_equal(ours_obs, theirs.unwrapped._get_obs())
    rng = np.random.default_rng(7)
    for t in range(200):
        a = rng.uniform(-1, 1, ours.action_space.shape)
        o1, r1, te1, tr1, i1 = ours.step(a)
        o2, r2, te2, tr2, i2 = theirs.step(a)
        assert np.array_equal(o1, o2), f"step {t}: observations differ"
        assert abs(r1 - r2) <= 1e-12, f"step {t}: rewards {r1} and {r2}"
        assert (te1, tr1) == (te2, tr2), f"step {t}"
        for k in i1:
            assert abs(i1[k] - i2[k]) <= 1e-12, f"step {t}: info[{k!r}] {i1[k]} and {i2[k]}"
        if te1:
            break


def test_render_mode_rgb_array_is_accepted_with_a_warning():
    # Stable-Baselines3's make_vec_env passes render_mode="rgb_array" by default; nothing renders.
    with pytest.warns(UserWarning, match="do not render"):
        env = gym.make("edirl/Hopper-v5", render_mode="rgb_array")
    assert env.unwrapped.render_mode is None and env.unwrapped.render() is None
    env.reset(seed=0)
    env.step(env.action_space.sample())
