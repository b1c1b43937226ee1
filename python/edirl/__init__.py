"""edirl: environment design for inverse reinforcement learning (Kleine Buening et al., ICML 2024).

The tabular engine on numpy arrays:

* :class:`Transitions` and :class:`Mdp` (dense ``[S, A, S]`` arrays or sparse rows), :meth:`Mdp.solve` (value
  iteration) and :meth:`Mdp.boltzmann_policy`;
* :func:`demonstrate`: demonstrations of a Boltzmann-rational expert, as :class:`Trajectory` objects;
* :func:`birl`: multi-environment Bayesian IRL (Metropolis-Hastings), returning a :class:`BirlResult`;
* :func:`bayesian_regret` and :func:`maximin_design`: the Bayesian regret of an environment under a belief and
  the maximin choice over a candidate set;
* :class:`StructuredSet` and :func:`structured_design`: a set of state-individual transition choices and its
  maximin environment by extended value iteration with the polish step (or exhaustive search on tiny sets);
* :func:`maze_experiment`: the paper's discrete maze experiment for one seed.

The continuous tasks (MuJoCo Hopper, HalfCheetah, Swimmer, Ant, Walker2d and the point-mass maze) with their
designs, stepped in Rust:

* :mod:`edirl.envs`: gymnasium environments, registered on import as ``edirl/Hopper-v5``, ...,
  ``edirl/PointMaze-v0`` (``gymnasium.make("edirl/Hopper-v5", design="demo:3")``), and
  :class:`~edirl.envs.EdirlVectorEnv` (``gymnasium.make_vec``); :class:`TaskEnv` and :class:`VecTaskEnv` are
  their Rust halves;
* :class:`LearnedReward`: a reward learned by ``edirl airl train`` as a callable on observation arrays;
* :func:`read_trajectories` (``edirl expert rollouts``' JSON Lines as numpy arrays) and
  :func:`edirl.trajectories.to_imitation`;
* :func:`continuous_experiment`: the paper's continuous experiment (ED-AIRL, DR-AIRL, AIRL, GAIL, BC, RIME;
  Table 1), as ``edirl continuous`` runs it, resumable unit by unit, locally or on Ray (:mod:`edirl.ray_exec`).

Invalid input raises ``ValueError`` whose message starts with the offending field.
"""

from ._edirl import (
    BirlResult,
    LearnedReward,
    TaskEnv,
    VecTaskEnv,
    Mdp,
    Solution,
    StructuredSet,
    Trajectory,
    Transitions,
    __version__,
    bayesian_regret,
    birl,
    continuous_experiment,
    demonstrate,
    maximin_design,
    maze_experiment,
    read_trajectories,
    structured_design,
)
from . import envs, trajectories
from . import ray_exec  # noqa: F401  (units of work on Ray; imports ray only when it runs units)

__all__ = [
    "BirlResult",
    "LearnedReward",
    "TaskEnv",
    "VecTaskEnv",
    "Mdp",
    "Solution",
    "StructuredSet",
    "Trajectory",
    "Transitions",
    "__version__",
    "bayesian_regret",
    "birl",
    "continuous_experiment",
    "demonstrate",
    "maximin_design",
    "maze_experiment",
    "read_trajectories",
    "structured_design",
    "envs",
    "trajectories",
]
