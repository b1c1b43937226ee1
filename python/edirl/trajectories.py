"""Expert demonstrations and rollouts of the continuous tasks (``edirl expert rollouts``' JSON Lines).

:func:`read_trajectories` gives numpy arrays; :func:`to_imitation` turns them into the ``imitation`` library's
``TrajectoryWithRew`` (needs ``imitation``, an optional dependency that pulls in torch).
"""

from __future__ import annotations

from typing import Any, Dict, List, Sequence

from ._edirl import read_trajectories


def to_imitation(trajectories: Sequence[Dict[str, Any]]) -> List[Any]:
    """``imitation.data.types.TrajectoryWithRew`` of each trajectory read by :func:`read_trajectories`
    (``obs`` with one row more than ``acts``, ``terminal`` from ``terminated``, ``infos=None``).

    Raises ``ImportError`` when ``imitation`` is not installed.
    """
    try:
        from imitation.data.types import TrajectoryWithRew
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("to_imitation needs the imitation package (pip install imitation)") from e
    return [
        TrajectoryWithRew(
            obs=t["obs"], acts=t["acts"], infos=None, terminal=bool(t["terminated"]), rews=t["rewards"].astype("float32")
        )
        for t in trajectories
    ]


__all__ = ["read_trajectories", "to_imitation"]
