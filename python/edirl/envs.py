"""The continuous tasks as gymnasium environments with designs (environment parameters).

Importing :mod:`edirl` (or this module) registers with gymnasium:

=========================  ============  ====================  ==========================
id                         task          obs / action dims     ``max_episode_steps``
=========================  ============  ====================  ==========================
``edirl/Hopper-v5``        hopper        11 / 3                1000
``edirl/HalfCheetah-v5``   halfcheetah   17 / 6                1000
``edirl/Swimmer-v5``       swimmer       8 / 2                 1000
``edirl/Ant-v5``           ant           105 / 8               1000
``edirl/Walker2d-v5``      walker2d      17 / 6                1000
``edirl/PointMaze-v0``     maze          5 / 2                 250
=========================  ============  ====================  ==========================

``gymnasium.make("edirl/Hopper-v5", design="demo:3")``: ``design`` is ``"base"`` (the task's own model),
``"demo:K"`` or ``"test:K"`` (key K of the published design sets, ``mujoco/assets/env-sets/<task>/``, compiled into
the package), or a dict of design parameters with the fields of those files (``{"gravity": -12.0, "mass_02":
4.0}``; the maze: ``{"params_id": 0, "wall_1": True, "wall_1_x1": ...}``). A bad design raises ``ValueError``
naming the field.

The physics, observations and rewards are the Rust side's (``edirl_mujoco``: gymnasium v5 conventions, checked
bitwise against gymnasium 1.4 with ``mujoco==3.17.0``): observations are float64, actions a float32 ``Box`` over
the design's actuator control ranges (as gymnasium's MuJoCo environments). ``step`` puts the reward's components
in ``info`` (``reward_forward``, ``reward_ctrl``, ``reward_survive``, Ant's ``reward_contact``, the maze's
``reward_target``; they add up to the reward) with ``x_position`` and ``x_velocity``. Non-finite actions raise
``ValueError``. Rendering is not implemented (``render_mode`` must be ``None``).

:class:`EdirlVectorEnv` (``gymnasium.make_vec("edirl/Hopper-v5", num_envs=8)``) steps the copies in Rust.
"""

from __future__ import annotations

import warnings
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import gymnasium as gym

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._edirl import TaskEnv, VecTaskEnv

DesignSpec = Union[str, Dict[str, Any]]

#: gymnasium id -> (task name, max_episode_steps)
ENV_IDS: Dict[str, Tuple[str, int]] = {
    "edirl/Hopper-v5": ("hopper", 1000),
    "edirl/HalfCheetah-v5": ("halfcheetah", 1000),
    "edirl/Swimmer-v5": ("swimmer", 1000),
    "edirl/Ant-v5": ("ant", 1000),
    "edirl/Walker2d-v5": ("walker2d", 1000),
    "edirl/PointMaze-v0": ("maze", 250),
}

_SEED_BOUND = 2**63


def _seed_of(seed: Any, field: str = "seed") -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{field}: expected a non-negative int, got {seed!r}")
    if seed >= 2**64:
        raise ValueError(f"{field}: {seed} does not fit in 64 bits")
    return int(seed)


def _check_options(options: Optional[Dict[str, Any]]) -> Optional[Dict[str, Any]]:
    if options is None:
        return None
    unknown = sorted(set(options) - {"qpos", "qvel"})
    if unknown:
        raise ValueError(f"options: unknown key {unknown[0]!r} (expected 'qpos' and 'qvel')")
    if ("qpos" in options) != ("qvel" in options):
        raise ValueError("options: 'qpos' and 'qvel' go together")
    return options


class EdirlEnv(gym.Env):
    """One continuous task with a design, stepped in Rust.

    Args:
        task: ``hopper``, ``halfcheetah``, ``swimmer``, ``ant``, ``walker2d`` or ``maze``.
        design: ``"base"``, ``"demo:K"``, ``"test:K"`` or a dict of design parameters.
        terminate_when_unhealthy: Hopper, Walker2d, Ant: end episodes when the robot falls (gymnasium's
            default); ``False`` gives fixed-horizon episodes, as adversarial IRL prefers.
        render_mode: must be ``None`` (rendering is not implemented).

    ``reset(seed=s)`` resets the Rust environment with seed ``s`` (the same state as ``MujocoEnv::reset(s)``);
    ``reset()`` draws a seed from :attr:`np_random`. ``options={"qpos": ..., "qvel": ...}`` then sets the state
    (gymnasium's ``set_state``). Episodes are not truncated here: ``gymnasium.make`` adds the TimeLimit.
    """

    metadata: Dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        task: str,
        design: DesignSpec = "base",
        terminate_when_unhealthy: bool = True,
        render_mode: Optional[str] = None,
    ) -> None:
        if render_mode == "rgb_array":
            # Stable-Baselines3's make_vec_env asks for it by default (for video recorders it may never attach):
            # accept it, say that frames are not available, and render nothing.
            warnings.warn("edirl environments do not render: render_mode 'rgb_array' ignored, render() returns None",
                          stacklevel=2)
        elif render_mode is not None:
            raise ValueError(f"render_mode: rendering is not implemented (got {render_mode!r}, expected None)")
        self.render_mode = None
        self._sim = TaskEnv(task, design, None, terminate_when_unhealthy)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self._sim.obs_dim,), dtype=np.float64)
        self.action_space = spaces.Box(
            self._sim.action_low.astype(np.float32), self._sim.action_high.astype(np.float32), dtype=np.float32
        )

    @property
    def task(self) -> str:
        """The task's name (``hopper``, ..., ``walker``, ``maze``)."""
        return self._sim.task

    @property
    def design(self) -> str:
        """The design as given (``base``, ``demo:K``, ``test:K``, ``custom``)."""
        return self._sim.design

    @property
    def dt(self) -> float:
        """Simulated seconds per step."""
        return self._sim.dt

    @property
    def qpos(self) -> np.ndarray:
        return self._sim.qpos

    @property
    def qvel(self) -> np.ndarray:
        return self._sim.qvel

    def set_state(self, qpos: Any, qvel: Any) -> None:
        """Sets the joint positions and velocities and runs ``mj_forward`` (the maze's qpos is relative to its
        start)."""
        self._sim.set_state(qpos, qvel)

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[np.ndarray, Dict[str, Any]]:
        if seed is not None:
            seed = _seed_of(seed)
        options = _check_options(options)
        super().reset(seed=seed)
        rust_seed = seed if seed is not None else int(self.np_random.integers(_SEED_BOUND))
        obs = self._sim.reset(rust_seed)
        if options is not None and "qpos" in options:
            self._sim.set_state(options["qpos"], options["qvel"])
            obs = self._sim.obs()
        return obs, {}

    def step(self, action: Any) -> Tuple[np.ndarray, float, bool, bool, Dict[str, Any]]:
        return self._sim.step(action)

    def render(self) -> None:
        """Not implemented (``render_mode`` is always ``None``)."""
        return None


class EdirlVectorEnv(VectorEnv):
    """``num_envs`` copies of a continuous task stepped in Rust (optionally in parallel over copies, with results
    independent of the thread count), with gymnasium's NEXT_STEP autoreset: the step after a copy terminates or
    truncates resets it and returns its reset observation with reward 0, ``terminated`` and ``truncated`` False.

    Args:
        task: as :class:`EdirlEnv`.
        num_envs: number of copies (the length of ``design`` when it is a list).
        design: one design for every copy, or a list with one design per copy.
        max_episode_steps: truncation length (default: the task's, 1000 or 250 for the maze).
        terminate_when_unhealthy: as :class:`EdirlEnv`.
        parallel: step the copies on rayon's thread pool (``RAYON_NUM_THREADS`` sets its size).

    ``reset(seed=s)`` seeds copy i with ``s + i`` (as ``SyncVectorEnv``) or with ``seed[i]`` for a list; later
    episodes of a copy use seeds drawn from its first. ``info`` maps each reward component to an array over copies
    and ``"_" + key`` to the mask of copies that stepped (not reset) in that call. The action space is the union
    of the copies' control ranges.
    """

    metadata: Dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        task: str,
        num_envs: Optional[int] = None,
        design: Union[DesignSpec, Sequence[DesignSpec]] = "base",
        max_episode_steps: Optional[int] = None,
        terminate_when_unhealthy: bool = True,
        parallel: bool = True,
        render_mode: Optional[str] = None,
    ) -> None:
        if render_mode == "rgb_array":
            # Stable-Baselines3's make_vec_env asks for it by default (for video recorders it may never attach):
            # accept it, say that frames are not available, and render nothing.
            warnings.warn("edirl environments do not render: render_mode 'rgb_array' ignored, render() returns None",
                          stacklevel=2)
        elif render_mode is not None:
            raise ValueError(f"render_mode: rendering is not implemented (got {render_mode!r}, expected None)")
        self.render_mode = None
        if num_envs is not None and (isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1):
            raise ValueError(f"num_envs: expected a positive int, got {num_envs!r}")
        self._sim = VecTaskEnv(task, design, num_envs, max_episode_steps, terminate_when_unhealthy, parallel)
        self.num_envs = self._sim.num_envs
        low, high = self._sim.action_bounds
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(self._sim.obs_dim,), dtype=np.float64)
        self.single_action_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    @property
    def task(self) -> str:
        return self._sim.task

    @property
    def designs(self) -> List[str]:
        """The design of each copy, as given."""
        return self._sim.designs

    def reset(
        self,
        *,
        seed: Optional[Union[int, Sequence[int]]] = None,
        options: Optional[Dict[str, Any]] = None,
    ) -> Tuple[np.ndarray, Dict[str, Any]]:
        if options:
            raise ValueError(f"options: not supported by the vector environment (got {sorted(options)})")
        n = self.num_envs
        if seed is None:
            seeds = [int(s) for s in self.np_random.integers(_SEED_BOUND, size=n)]
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(int(seed))
            seeds = [_seed_of(int(seed) + i) for i in range(n)]
        else:
            seeds = [_seed_of(s, f"seed[{i}]") for i, s in enumerate(seed)]
            if len(seeds) != n:
                raise ValueError(f"seed: expected {n} seeds, got {len(seeds)}")
        return self._sim.reset(seeds), {}

    def step(self, actions: Any) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Dict[str, Any]]:
        return self._sim.step(actions)

    def render(self) -> None:
        return None


class LearnedRewardWrapper(gym.Wrapper):
    """Replaces the environment's reward by a learned one: transition ``t`` gets ``R(s_t)``, the learned reward
    of the observation before the step (as the Rust side's ``LearnedRewardFn``, without its online
    standardisation). The true reward moves to ``info["true_reward"]``.

    ``LearnedRewardWrapper(gym.make("edirl/Hopper-v5", design="test:25"), edirl.LearnedReward.load(path))``
    """

    def __init__(self, env: gym.Env, reward: Any) -> None:
        super().__init__(env)
        dim = env.observation_space.shape
        if getattr(reward, "obs_dim", None) is not None and dim != (reward.obs_dim,):
            raise ValueError(f"reward: learned on {reward.obs_dim} observations, the environment has shape {dim}")
        self._reward = reward
        self._obs: Optional[np.ndarray] = None

    def reset(self, **kwargs: Any) -> Tuple[Any, Dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> Tuple[Any, float, bool, bool, Dict[str, Any]]:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset before step")
        before = self._obs
        obs, true_reward, terminated, truncated, info = self.env.step(action)
        self._obs = obs
        info = dict(info, true_reward=true_reward)
        return obs, float(self._reward(np.asarray(before)[None, :])[0]), terminated, truncated, info


def register_envs() -> None:
    """Registers the ``edirl/...`` ids with gymnasium (done on ``import edirl``; calling it again is harmless)."""
    for env_id, (task, steps) in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="edirl.envs:EdirlEnv",
            vector_entry_point="edirl.envs:EdirlVectorEnv",
            max_episode_steps=steps,
            kwargs={"task": task},
        )


register_envs()
