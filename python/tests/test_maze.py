"""The maze experiment at tiny settings."""

import pytest

import edirl

TINY = dict(
    rounds=2,
    trajectories_per_round=1,
    mcmc_steps=400,
    chains=2,
    design_samples=20,
    candidates=5,
    test_mazes=2,
    polish={"max_passes": 1, "max_evals": 4},
)


def strip_times(summary):
    for run in summary["runs"]:
        run.pop("seconds")
        for r in run["rounds"]:
            r.pop("design_seconds")
            r.pop("inference_seconds")
    return summary


def test_tiny_maze_experiment():
    s = edirl.maze_experiment("original", ("ed", "dr", "fixed"), 3, **TINY)
    assert s["seed"] == 3 and s["settings"]["rounds"] == 2 and s["settings"]["candidates"] == 5
    assert s["settings"]["methods"] == ["ed", "dr", "fixed"]
    assert [r["method"] for r in s["runs"]] == ["ed", "dr", "fixed"]
    n_states = len(s["layout"].replace("\n", ""))
    for run in s["runs"]:
        assert [r["round"] for r in run["rounds"]] == [1, 2]
        for r in run["rounds"]:
            assert len(r["demonstrations"]) == 1 and len(r["demonstrations"][0]["steps"]) == 18
            assert len(r["posterior"]["mean"]) == n_states == 81
            assert r["posterior"]["n_chains"] == 2
            assert 0 <= r["goals_recovered"] <= s["layout"].count("G") and r["test_loss"] >= -1e-9
    assert all(r["env"] == "base" for r in s["runs"][2]["rounds"])
    assert all(r["regret"] >= 0.0 for r in s["runs"][0]["rounds"])
    assert [(a["method"], a["round"]) for a in s["aggregate"]] == [(m, k) for m in ("ed", "dr", "fixed") for k in (1, 2)]
    # The same seed gives the same rounds.
    again = edirl.maze_experiment("original", ("ed", "dr", "fixed"), 3, **TINY)
    assert strip_times(again) == strip_times(s)


def test_maze_layout_as_text_and_one_method():
    text = edirl.maze_experiment("lava-bars", ("fixed",), 0, **TINY)["layout"]
    s = edirl.maze_experiment(text, ["fixed"], 0, **TINY)
    assert [r["method"] for r in s["runs"]] == ["fixed"] and s["layout"] == text


@pytest.mark.parametrize(
    "kwargs, start",
    [
        (dict(methods=["ed", "magic"]), "methods: unknown method `magic`"),
        (dict(methods=["ed", "ed"]), "methods[1]: `ed` is listed twice"),
        (dict(rounds=0), "rounds:"),
        (dict(gamma=1.0), "gamma: must lie in [0, 1)"),
        (dict(roundz=1), "settings: unknown field `roundz`"),
        (dict(burn_in_fraction=1.0), "burn_in_fraction: must lie in [0, 1)"),
        (dict(burn_in_fraction=float("nan")), "burn_in_fraction: must be finite"),
        (dict(slip=float("inf")), "slip: must be finite"),
        (dict(polish={"max_passes": 1, "max_evals": float("nan")}), "polish: must be finite"),
        (dict(layout="no/such/maze.txt"), "layout: "),
    ],
)
def test_maze_errors_name_the_field(kwargs, start):
    args = {**TINY, **kwargs}
    with pytest.raises(ValueError) as e:
        edirl.maze_experiment(**args)
    assert str(e.value).startswith(start), str(e.value)
