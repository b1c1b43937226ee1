"""edirl: environment design for inverse reinforcement learning (Kleine Buening et al., ICML 2024).

The tabular engine on numpy arrays:

* :class:`Transitions` and :class:`Mdp` (dense ``[S, A, S]`` arrays or sparse rows), :meth:`Mdp.solve` (value
  iteration) and :meth:`Mdp.boltzmann_policy`;
* :func:`demonstrate`: demonstrations of a Boltzmann-rational expert, as :class:`Trajectory` objects;
* :func:`birl`: multi-environment Bayesian IRL (Metropolis-Hastings), returning a :class:`BirlResult`;
* :func:`bayesian_regret` and :func:`maximin_design`: the Bayesian regret of an environment under a belief and
  the maximin choice over a candidate set;
* :func:`maze_experiment`: the paper's discrete maze experiment for one seed.

Invalid input raises ``ValueError`` whose message starts with the offending field.
"""

from ._edirl import (
    BirlResult,
    Mdp,
    Solution,
    Trajectory,
    Transitions,
    __version__,
    bayesian_regret,
    birl,
    demonstrate,
    maximin_design,
    maze_experiment,
)
from . import ray_exec  # noqa: F401  (units of work on Ray; imports ray only when it runs units)

__all__ = [
    "BirlResult",
    "Mdp",
    "Solution",
    "Trajectory",
    "Transitions",
    "__version__",
    "bayesian_regret",
    "birl",
    "demonstrate",
    "maximin_design",
    "maze_experiment",
]
