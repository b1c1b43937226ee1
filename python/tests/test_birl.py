"""Demonstrations and multi-environment BIRL."""

import numpy as np
import pytest

import edirl


def hub(swap=False):
    """State 0: action 0 -> state 1, action 1 -> state 2 (swapped if `swap`); 1 and 2 are absorbing."""
    nxt = [[2, 1] if swap else [1, 2], [1, 1], [2, 2]]
    return edirl.Transitions.deterministic(nxt)


def test_demonstrations_are_seeded_and_follow_the_expert():
    m = edirl.Mdp(hub(), [0.0, 1.0, 0.0], 0.9, [1.0, 0.0, 0.0])
    a = edirl.demonstrate(m, 1000.0, 3, 5, seed=7)
    assert a == edirl.demonstrate(m, 1000.0, 3, 5, seed=7)
    assert len(a) == 5 and all(len(t) == 3 and t.env == "base" and t.end == 1 for t in a)
    for t in a:
        assert t.states.tolist() == [0, 1, 1] and t.actions[0] == 0


def test_demonstration_frequencies_match_the_boltzmann_policy():
    # Two states, action 0 stays, 1 switches, r = (0, 1), gamma 0.5: from state 0, pi(switch) = 1 / (1 + e^-1).
    m = edirl.Mdp(edirl.Transitions.deterministic([[0, 1], [1, 0]]), [0.0, 1.0], 0.5, [1.0, 0.0])
    d = edirl.demonstrate(m, 2.0, 1, 4000, seed=3, env_id="two")
    assert {t.env for t in d} == {"two"}
    freq = np.mean([t.actions[0] for t in d])
    assert abs(freq - 1.0 / (1.0 + np.exp(-1.0))) < 0.03, freq


def test_demonstrate_errors():
    m = edirl.Mdp(hub(), [0.0, 1.0, 0.0], 0.9, [1.0, 0.0, 0.0])
    for args, start in [((0.0, 3, 1), "beta:"), ((1.0, 0, 1), "horizon:"), ((1.0, 3, -1), "n:")]:
        with pytest.raises(ValueError, match="^" + start):
            edirl.demonstrate(m, *args)


def test_trajectory_round_trip_and_errors():
    t = edirl.Trajectory(np.array([0, 1]), [1, 0], env="e", end=2)
    assert t.states.tolist() == [0, 1] and t.actions.tolist() == [1, 0] and t.env == "e" and t.end == 2
    with pytest.raises(ValueError, match=r"^actions: expected 2 values \(one per state\), found 1"):
        edirl.Trajectory([0, 1], [1])
    with pytest.raises(ValueError, match=r"^states\[1\]: -1 is not a non-negative integer index"):
        edirl.Trajectory([0, -1], [1, 0])
    with pytest.raises(ValueError, match=r"^actions\[0\]: 0.5 is not"):
        edirl.Trajectory([0], [0.5])


def run(trajs, envs, **kw):
    return edirl.birl(trajs, envs, 0.9, beta=5.0, burn_in=400, steps=800, chains=2, seed=1, **kw)


def test_posterior_mean_moves_towards_the_demonstrated_goal():
    truth = [0.0, 1.0, 0.0]
    base = edirl.Mdp(hub(), truth, 0.9, [1.0, 0.0, 0.0])
    swapped = edirl.Mdp(hub(swap=True), truth, 0.9, [1.0, 0.0, 0.0])
    trajs = edirl.demonstrate(base, 30.0, 2, 5, seed=0) + edirl.demonstrate(swapped, 30.0, 2, 5, seed=1, env_id="swap")
    # The expert takes action 0 in `base` and action 1 in `swap`: both lead to state 1.
    assert {(t.env, int(t.actions[0])) for t in trajs} == {("base", 0), ("swap", 1)}
    res = run(trajs, {"base": hub(), "swap": hub(swap=True).to_dense()})
    assert res.samples.shape == (res.n_samples, 3) and res.n_samples == 2 * 800
    np.testing.assert_allclose(res.mean, res.samples.mean(axis=0))
    np.testing.assert_allclose(res.sd, res.samples.std(axis=0, ddof=1))
    assert res.rhat.shape == (3,) and res.ess.shape == (3,)
    assert res.mean[1] - res.mean[2] > 0.3, res.mean
    # Without data the two goals are alike under the prior.
    prior = run([], {"base": hub()})
    assert abs(prior.mean[1] - prior.mean[2]) < 0.15, prior.mean
    assert np.all((res.samples >= 0.0) & (res.samples <= 1.0))
    assert 0.0 < res.acceptance < 1.0 and res.n_chains == 2


def test_birl_errors_name_the_field():
    traj = [edirl.Trajectory([0, 5], [0, 0])]
    with pytest.raises(ValueError, match=r"^trajectories: trajectory 0: steps\[1\]: state 5 is out of range"):
        run(traj, hub())
    with pytest.raises(ValueError, match=r"^trajectories: environment `nowhere`"):
        run([edirl.Trajectory([0], [0], env="nowhere")], {"base": hub()})
    with pytest.raises(ValueError, match=r"^environments\[\"b\"\]: has 2x2"):
        run([], {"a": hub(), "b": edirl.Transitions.deterministic([[0, 1], [1, 0]])})
    bad = hub().to_dense()
    bad[0, 0] = [0.0, 0.7, 0.0]
    with pytest.raises(ValueError, match=r"^environments\[\"a\"\]\[0\]\[0\]: probabilities sum to 0.7"):
        run([], {"a": bad})
    with pytest.raises(ValueError, match="^chains:"):
        edirl.birl([], hub(), 0.9, chains=0)
    with pytest.raises(ValueError, match="^prior:"):
        edirl.birl([], hub(), 0.9, prior=("uniform", 1.0, 0.0))
    with pytest.raises(ValueError, match="^gamma:"):
        edirl.birl([], hub(), 1.5)
    with pytest.raises(ValueError, match=r"^init: expected 3 values"):
        edirl.birl([], hub(), 0.9, init=[0.5])
