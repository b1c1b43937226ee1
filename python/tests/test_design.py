"""Bayesian regret and maximin design over a candidate set."""

import numpy as np
import pytest

import edirl

# Two reward samples that disagree on which goal is good; their mean is (0, 0.5, 0.5).
SAMPLES = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
START = [1.0, 0.0, 0.0]


def hub():
    """State 0 chooses goal 1 (action 0) or goal 2 (action 1); the goals are absorbing."""
    return edirl.Transitions.deterministic([[1, 2], [1, 1], [2, 2]])


def stuck():
    """State 0 is absorbing: no choice, so nothing to learn and no regret."""
    return edirl.Transitions.deterministic([[0, 0], [1, 1], [2, 2]])


def test_regret_by_hand():
    # gamma 0.5: V*_{r_i}(0) = 0.5 * 1 / (1 - 0.5) = 1 for both samples; V*_{mean}(0) = 0.5 * 0.5 / 0.5 = 0.5.
    r = edirl.bayesian_regret(hub(), SAMPLES, 0.5, START, vi_tol=1e-12)
    assert r["mean_optimal_value"] == pytest.approx(1.0, abs=1e-9)
    assert r["mean_reward_value"] == pytest.approx(0.5, abs=1e-9)
    assert r["regret"] == pytest.approx(0.5, abs=1e-9)
    assert edirl.bayesian_regret(stuck(), SAMPLES, 0.5, START)["regret"] == pytest.approx(0.0, abs=1e-9)
    # A point-mass belief has no regret anywhere.
    assert edirl.bayesian_regret(hub().to_dense(), [[0.0, 1.0, 0.0]], 0.5, START)["regret"] == pytest.approx(0.0, abs=1e-9)


def test_design_picks_the_informative_candidate():
    d = edirl.maximin_design([stuck(), hub(), stuck().to_dense()], SAMPLES, 0.5, START, vi_tol=1e-12)
    assert (d["best"], d["id"]) == (1, "1")
    np.testing.assert_allclose(d["regrets"], [0.0, 0.5, 0.0], atol=1e-9)
    assert d["regret"] == pytest.approx(0.5, abs=1e-9)
    named = edirl.maximin_design({"stuck": stuck(), "hub": hub()}, SAMPLES, 0.5, START)
    assert (named["best"], named["id"]) == (1, "hub")


def test_design_on_a_birl_posterior():
    # Demonstrations only from the stuck maze say nothing about the goals; design then prefers the hub.
    truth = [0.0, 1.0, 0.0]
    demos = edirl.demonstrate(edirl.Mdp(stuck(), truth, 0.9, START), 10.0, 3, 2, seed=0, env_id="stuck")
    post = edirl.birl(demos, {"stuck": stuck()}, 0.9, burn_in=200, steps=400, seed=2)
    d = edirl.maximin_design({"stuck": stuck(), "hub": hub()}, post, 0.9, START)
    assert d["id"] == "hub" and d["regrets"][0] == pytest.approx(0.0, abs=1e-6) and d["regret"] > 0.1


def test_design_errors_name_the_field():
    with pytest.raises(ValueError, match=r"^candidates\[1\]: has 2x2"):
        edirl.maximin_design([hub(), edirl.Transitions.deterministic([[0, 1], [1, 0]])], SAMPLES, 0.5, START)
    bad = hub().to_dense()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"^candidates\[0\]\[2\]\[1\]\[0\]: NaN is not a finite number"):
        edirl.maximin_design([bad], SAMPLES, 0.5, START)
    with pytest.raises(ValueError, match="^candidates: need at least one"):
        edirl.maximin_design([], SAMPLES, 0.5, START)
    with pytest.raises(ValueError, match="^samples: rewards have 2 states"):
        edirl.bayesian_regret(hub(), [[0.0, 1.0]], 0.5, START)
    with pytest.raises(ValueError, match=r"^samples: samples\[0\]\[1\]: NaN is not a finite number"):
        edirl.bayesian_regret(hub(), [[0.0, np.nan, 1.0]], 0.5, START)
    with pytest.raises(ValueError, match=r"^initial: probabilities sum to 2"):
        edirl.bayesian_regret(hub(), SAMPLES, 0.5, [1.0, 1.0, 0.0])
    with pytest.raises(ValueError, match=r"^gamma: discount -0.1"):
        edirl.bayesian_regret(hub(), SAMPLES, -0.1, START)
