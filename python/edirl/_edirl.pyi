"""Type stubs of the compiled extension ``edirl._edirl`` (re-exported by ``edirl``)."""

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

def maze_experiment(
    layout: str = "original",
    methods: Sequence[str] = ("ed", "dr", "fixed"),
    seed: int = 0,
    **settings: Any,
) -> dict[str, Any]:
    """The paper's maze experiment for one seed: ``layout``, ``settings``, ``seed``, ``runs``, ``aggregate``."""
