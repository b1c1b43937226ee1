"""Type stubs of the compiled extension ``edirl._edirl`` (re-exported by ``edirl``)."""

import os
from typing import Any, Mapping, Optional, Sequence, Tuple, TypedDict, Union, final

import numpy as np
import numpy.typing as npt

__version__: str

_TransitionsLike = Union["Transitions", npt.ArrayLike]

@final
class Transitions:
    """A transition function ``T[s, a, s']``; every row a probability distribution (tolerance 1e-6)."""

    def __new__(cls, probs: npt.ArrayLike) -> "Transitions":
        """Dense ``[S, A, S]`` probabilities. Raises ``ValueError`` naming the bad entry."""
    @staticmethod
    def from_rows(rows: Sequence[Sequence[Sequence[Tuple[int, float]]]]) -> "Transitions":
        """Sparse rows: ``rows[s][a]`` lists ``(next_state, probability)`` pairs."""
    @staticmethod
    def deterministic(next: npt.ArrayLike) -> "Transitions":
        """The successor table ``next[s, a]`` (integers) of a deterministic MDP."""
    @property
    def n_states(self) -> int: ...
    @property
    def n_actions(self) -> int: ...
    @property
    def is_sparse(self) -> bool:
        """Whether the engine stores it sparsely (compressed rows)."""
    def to_dense(self) -> npt.NDArray[np.float64]:
        """The ``[S, A, S]`` array."""

@final
class Solution:
    """What :meth:`Mdp.solve` returns."""

    @property
    def values(self) -> npt.NDArray[np.float64]:
        """``V*`` per state, ``[S]``."""
    @property
    def q(self) -> npt.NDArray[np.float64]:
        """``Q*(s, a)``, ``[S, A]``."""
    @property
    def policy(self) -> npt.NDArray[np.int64]:
        """A greedy optimal action per state (ties to the lowest action), ``[S]``."""
    @property
    def sweeps(self) -> int: ...
    @property
    def converged(self) -> bool: ...

@final
class Mdp:
    """A finite MDP with a state-only reward."""

    def __new__(
        cls, transitions: _TransitionsLike, reward: npt.ArrayLike, gamma: float, initial: npt.ArrayLike
    ) -> "Mdp":
        """``reward`` ``[S]``, ``gamma`` in ``[0, 1)``, ``initial`` a distribution ``[S]``.

        Raises ``ValueError`` with the engine's message naming the field.
        """
    @property
    def n_states(self) -> int: ...
    @property
    def n_actions(self) -> int: ...
    @property
    def gamma(self) -> float: ...
    @property
    def transitions(self) -> Transitions: ...
    @property
    def reward(self) -> npt.NDArray[np.float64]: ...
    @property
    def initial(self) -> npt.NDArray[np.float64]: ...
    def solve(self, tol: float = 1e-10, max_sweeps: int = 100000) -> Solution:
        """Value iteration from ``V = 0``; converged values are within ``tol * gamma / (1 - gamma)`` of ``V*``."""
    def boltzmann_policy(self, beta: float, tol: float = 1e-10) -> npt.NDArray[np.float64]:
        """``pi(a|s) ∝ exp(beta Q*(s, a))`` as ``[S, A]`` (rows sum to 1)."""

@final
class Trajectory:
    """One demonstration in environment ``env``: ``states[t]``, ``actions[t]``, and the ``end`` state if known."""

    def __new__(
        cls, states: npt.ArrayLike, actions: npt.ArrayLike, env: str = "base", end: Optional[int] = None
    ) -> "Trajectory": ...
    @property
    def env(self) -> str: ...
    @property
    def states(self) -> npt.NDArray[np.int64]: ...
    @property
    def actions(self) -> npt.NDArray[np.int64]: ...
    @property
    def end(self) -> Optional[int]: ...
    def __len__(self) -> int: ...

def demonstrate(
    mdp: Mdp, beta: float, horizon: int, n: int, seed: int = 0, env_id: str = "base"
) -> list[Trajectory]:
    """``n`` demonstrations of ``horizon`` steps by a Boltzmann-rational expert of inverse temperature ``beta``."""

@final
class BirlResult:
    """The posterior of :func:`birl`."""

    @property
    def samples(self) -> npt.NDArray[np.float64]:
        """Kept reward draws ``[n_samples, S]``, chain after chain."""
    @property
    def mean(self) -> npt.NDArray[np.float64]: ...
    @property
    def sd(self) -> npt.NDArray[np.float64]: ...
    @property
    def map(self) -> npt.NDArray[np.float64]:
        """The highest-posterior reward any chain visited."""
    @property
    def rhat(self) -> npt.NDArray[np.float64]:
        """Rank-normalised split R-hat per state (NaN where undefined)."""
    @property
    def ess(self) -> npt.NDArray[np.float64]:
        """Bulk effective sample size per state."""
    @property
    def rhat_max(self) -> float: ...
    @property
    def ess_min(self) -> float: ...
    @property
    def ess_mean(self) -> float: ...
    @property
    def acceptance(self) -> float: ...
    @property
    def n_chains(self) -> int: ...
    @property
    def n_samples(self) -> int: ...
    @property
    def final_step(self) -> list[float]: ...

def birl(
    trajectories: Sequence[Trajectory],
    environments: Union[Mapping[str, _TransitionsLike], _TransitionsLike],
    gamma: float,
    *,
    beta: float = 20.0,
    prior: Tuple[str, float, float] = ("uniform", 0.0, 1.0),
    burn_in: int = 1000,
    steps: int = 2000,
    thin: int = 1,
    chains: int = 2,
    step: float = 0.1,
    seed: int = 0,
    init: Optional[npt.ArrayLike] = None,
    vi_tol: float = 1e-7,
) -> BirlResult:
    """Multi-environment Bayesian IRL by Metropolis-Hastings; each trajectory's ``env`` keys ``environments``."""

class _Regret(TypedDict):
    regret: float
    mean_optimal_value: float
    mean_reward_value: float

class _Design(TypedDict):
    best: int
    id: str
    regret: float
    regrets: npt.NDArray[np.float64]

_Samples = Union[BirlResult, npt.ArrayLike]

def bayesian_regret(
    transitions: _TransitionsLike, samples: _Samples, gamma: float, initial: npt.ArrayLike, *, vi_tol: float = 1e-7
) -> _Regret:
    """``min_pi BR_P(T, pi)`` under the belief of reward ``samples`` (``[n, S]`` or a :class:`BirlResult`)."""

def maximin_design(
    candidates: Union[Sequence[_TransitionsLike], Mapping[str, _TransitionsLike]],
    samples: _Samples,
    gamma: float,
    initial: npt.ArrayLike,
    *,
    vi_tol: float = 1e-7,
) -> _Design:
    """Score each candidate by its Bayesian regret and pick the largest (earliest on ties)."""

class StructuredSet:
    """State-individual transition choices: state ``s`` offers ``base[s]`` (choice 0) plus its alternatives."""

    def __init__(
        self,
        base: _TransitionsLike,
        alternatives: Union[Sequence[Sequence[npt.ArrayLike]], Mapping[int, Sequence[npt.ArrayLike]]],
    ) -> None:
        """``alternatives``: per state a list of ``[A, S]`` blocks (a list of S lists, or ``{state: list}``)."""
    @property
    def n_states(self) -> int: ...
    @property
    def n_actions(self) -> int: ...
    @property
    def n_choices(self) -> npt.NDArray[np.int64]:
        """``|T_s|`` per state, the base included."""
    @property
    def log10_size(self) -> float:
        """``log10`` of the number of environments in the set."""
    def base_choice(self) -> npt.NDArray[np.int64]: ...
    def compose(self, choice: npt.ArrayLike) -> Transitions:
        """The transition function of a choice vector."""
    def id_of(self, choice: npt.ArrayLike) -> str:
        """``"base"`` or ``"s3=1,s7=2"``."""
    def parse_id(self, id: str) -> npt.NDArray[np.int64]: ...

class _PolishInfo(TypedDict):
    start_id: str
    start_regret: float
    passes: int
    moves: int
    evaluated: int

class _StructuredDesign(TypedDict, total=False):
    choice: npt.NDArray[np.int64]
    id: str
    regret: float
    transitions: Transitions
    sweeps: int
    stop: str
    evaluated: list[tuple[str, float]]
    polish: Optional[_PolishInfo]
    members: int

def structured_design(
    set: StructuredSet,
    samples: _Samples,
    gamma: float,
    initial: npt.ArrayLike,
    *,
    method: str = "extended_vi",
    tol: float = 1e-6,
    max_sweeps: int = 200,
    max_evaluated: int = 16,
    polish: bool = True,
    polish_passes: int = 4,
    polish_evals: int = 12,
    vi_tol: float = 1e-7,
    limit: int = 100000,
) -> _StructuredDesign:
    """The maximin environment of a structured set: extended VI + polish, or ``method="exhaustive"``."""

def maze_experiment(
    layout: str = "original",
    methods: Sequence[str] = ("ed", "dr", "fixed"),
    seed: int = 0,
    **settings: Any,
) -> dict[str, Any]:
    """The paper's maze experiment for one seed: ``layout``, ``settings``, ``seed``, ``runs``, ``aggregate``."""

def continuous_experiment(
    out: Union[str, "os.PathLike[str]"],
    *,
    task: str = "maze",
    methods: str = "ed,dr,airl",
    seeds: int = 3,
    profile: str = "small",
    seed: int = 0,
    config: Optional[Union[str, "os.PathLike[str]"]] = None,
    budget: bool = False,
    jobs: Optional[int] = None,
    executor: str = "local",
    address: Optional[str] = None,
    ray_binary: Optional[Union[str, "os.PathLike[str]"]] = None,
    ray_python: Optional[Union[str, "os.PathLike[str]"]] = None,
    quiet: bool = False,
    report_only: bool = False,
) -> dict[str, Any]:
    """The paper's continuous experiment into ``out`` (``edirl continuous``, in-process, GIL released), returning
    ``report.json``: ``rows`` (Table 1 / 3), ``runs``, ``selections``, ``candidates``, ``budget``, ``cost``.
    Resumable: call again with the same arguments to continue; finished units are never rerun.
    ``report_only=True`` runs nothing and returns the report of the units already done (partial after a killed
    run: ``stopped`` and ``incomplete`` then say what is missing).
    ``executor="ray"`` needs ``ray_binary`` (the ``edirl`` CLI binary on every worker). ``ValueError`` for bad
    arguments (naming the flag), ``RuntimeError`` for a failed run."""

# --- the continuous tasks (edirl.envs wraps these as gymnasium environments) ---------------------------------------

_DesignSpec = Union[str, Mapping[str, Any]]

@final
class TaskEnv:
    """One copy of a continuous task with a design, stepped in Rust.

    ``task``: ``hopper``, ``halfcheetah``, ``swimmer``, ``ant``, ``walker2d`` or ``maze``; ``design``: ``"base"``,
    ``"demo:K"``, ``"test:K"`` or a dict of design parameters; ``max_episode_steps=None`` never truncates.
    """

    def __new__(
        cls,
        task: str,
        design: Optional[_DesignSpec] = None,
        max_episode_steps: Optional[int] = None,
        terminate_when_unhealthy: bool = True,
    ) -> "TaskEnv": ...
    @property
    def task(self) -> str: ...
    @property
    def design(self) -> str:
        """``base``, ``demo:K``, ``test:K`` or ``custom``."""
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def action_low(self) -> npt.NDArray[np.float64]: ...
    @property
    def action_high(self) -> npt.NDArray[np.float64]: ...
    @property
    def dt(self) -> float: ...
    @property
    def info_keys(self) -> list[str]: ...
    @property
    def qpos(self) -> npt.NDArray[np.float64]: ...
    @property
    def qvel(self) -> npt.NDArray[np.float64]: ...
    def reset(self, seed: int) -> npt.NDArray[np.float64]:
        """Resets with the reset noise drawn from ``seed``; returns the observation."""
    def step(self, action: npt.ArrayLike) -> Tuple[npt.NDArray[np.float64], float, bool, bool, dict[str, float]]:
        """``(obs, reward, terminated, truncated, info)``; non-finite or misshapen actions raise ``ValueError``."""
    def obs(self) -> npt.NDArray[np.float64]: ...
    def set_state(self, qpos: npt.ArrayLike, qvel: npt.ArrayLike) -> None:
        """Sets qpos and qvel and runs ``mj_forward``."""

@final
class VecTaskEnv:
    """``num_envs`` copies of a continuous task stepped in Rust, NEXT_STEP autoreset."""

    def __new__(
        cls,
        task: str,
        designs: Optional[Union[_DesignSpec, Sequence[_DesignSpec]]] = None,
        num_envs: Optional[int] = None,
        max_episode_steps: Optional[int] = None,
        terminate_when_unhealthy: bool = True,
        parallel: bool = True,
    ) -> "VecTaskEnv": ...
    @property
    def num_envs(self) -> int: ...
    @property
    def task(self) -> str: ...
    @property
    def designs(self) -> list[str]: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def action_bounds(self) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """The union of the copies' control ranges, ``(low, high)``."""
    @property
    def info_keys(self) -> list[str]: ...
    def reset(self, seeds: Sequence[int]) -> npt.NDArray[np.float64]:
        """Copy i reset with ``seeds[i]``; observations ``[num_envs, obs_dim]``."""
    def step(
        self, actions: npt.ArrayLike
    ) -> Tuple[
        npt.NDArray[np.float64],
        npt.NDArray[np.float64],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        dict[str, npt.NDArray[Any]],
    ]:
        """``actions [num_envs, action_dim]`` -> ``(obs, rewards, terminated, truncated, info)``."""

@final
class LearnedReward:
    """A learned state-only reward (``edirl airl train``'s ``reward.json``): the mean of AIRL's last snapshots
    of ``g`` on standardised observations, computed in float32."""

    @staticmethod
    def load(path: Union[str, "os.PathLike[str]"]) -> "LearnedReward": ...
    def __call__(self, obs: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Rewards ``[n]`` of observations ``[n, obs_dim]``."""
    @property
    def obs_dim(self) -> int: ...
    @property
    def task(self) -> str: ...
    @property
    def designs(self) -> list[str]: ...
    @property
    def method(self) -> str: ...
    @property
    def n_snapshots(self) -> int: ...
    @property
    def config(self) -> Optional[dict[str, Any]]:
        """The settings it was trained with (``iterations``, ``gamma``, ``reward_mode``, ``ppo``, ...), or None
        for files written before it was kept."""

class _TrajectoryDict(TypedDict):
    obs: npt.NDArray[np.float32]
    acts: npt.NDArray[np.float32]
    rewards: npt.NDArray[np.float64]
    terminated: bool
    task: str
    design: str

def read_trajectories(path: Union[str, "os.PathLike[str]"]) -> list[_TrajectoryDict]:
    """``edirl expert rollouts``' JSON Lines as numpy arrays (each dict also has ``"return"``)."""
