"""Structured environment sets and maximin design over them (extended value iteration + polish, exhaustive)."""

import numpy as np
import pytest

import edirl

SAMPLES = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
START = [1.0, 0.0, 0.0]


def stuck():
    """Every state absorbing: nothing to learn, no regret."""
    return edirl.Transitions.deterministic([[0, 0], [1, 1], [2, 2]])


def hub_block():
    """State 0's rows of the hub: action 0 goes to goal 1, action 1 to goal 2."""
    return np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def test_set_basics_and_ids():
    s = edirl.StructuredSet(stuck(), {0: [hub_block()], 2: [np.array([[1.0, 0, 0], [0, 1.0, 0]])]})
    assert (s.n_states, s.n_actions) == (3, 2)
    np.testing.assert_array_equal(s.n_choices, [2, 1, 2])
    assert s.log10_size == pytest.approx(np.log10(4))
    np.testing.assert_array_equal(s.base_choice(), [0, 0, 0])
    assert s.id_of([0, 0, 0]) == "base" and s.id_of([1, 0, 1]) == "s0=1,s2=1"
    np.testing.assert_array_equal(s.parse_id("s0=1,s2=1"), [1, 0, 1])
    dense = s.compose([1, 0, 1]).to_dense()
    np.testing.assert_array_equal(dense[0], hub_block())
    np.testing.assert_array_equal(dense[1], stuck().to_dense()[1])
    np.testing.assert_array_equal(dense[2], [[1.0, 0, 0], [0, 1.0, 0]])
    # The list form is the same set.
    same = edirl.StructuredSet(stuck().to_dense(), [[hub_block()], [], [np.array([[1.0, 0, 0], [0, 1.0, 0]])]])
    np.testing.assert_array_equal(same.compose([1, 0, 1]).to_dense(), dense)


def test_design_by_hand():
    # gamma 0.5: the hub at state 0 has regret 0.5 (see test_design.py), the stuck base 0.
    s = edirl.StructuredSet(stuck(), {0: [hub_block()]})
    for method in ("extended_vi", "exhaustive"):
        d = edirl.structured_design(s, SAMPLES, 0.5, START, method=method, vi_tol=1e-12)
        assert d["id"] == "s0=1", method
        np.testing.assert_array_equal(d["choice"], [1, 0, 0])
        assert d["regret"] == pytest.approx(0.5, abs=1e-9)
        np.testing.assert_array_equal(d["transitions"].to_dense()[0], hub_block())
    d = edirl.structured_design(s, SAMPLES, 0.5, START)
    assert d["stop"] in ("converged", "cycled", "sweep_cap") and d["sweeps"] >= 1
    assert ("base", pytest.approx(0.0, abs=1e-9)) in [(i, g) for i, g in d["evaluated"]]
    assert d["polish"]["evaluated"] >= 1
    assert edirl.structured_design(s, SAMPLES, 0.5, START, polish=False)["polish"] is None
    assert edirl.structured_design(s, SAMPLES, 0.5, START, method="exhaustive")["members"] == 2


def random_set(rng, ns=4, na=2, alts=1):
    def rows():
        return rng.dirichlet(np.full(ns, 0.3), size=na)

    base = np.stack([rows() for _ in range(ns)])
    return edirl.StructuredSet(base, [[rows() for _ in range(alts)] for _ in range(ns)])


def test_extended_vi_with_polish_finds_the_exhaustive_maximin():
    # Random 4-state sets with 30 reward samples each. The returned environment is a member, so its regret can
    # never exceed the exhaustive maximum, and the polish step can only improve on extended VI alone. Measured on
    # seeds 0-39: with 2 choices per state (16 members) the polished result is the maximin on 40/40 (extended VI
    # alone 18/40); with 3 choices per state (81 members) on 37/40 (alone 8/40; the misses are local optima of
    # single- and paired-state moves, 0.2-4% below the maximum). The thresholds below are those measurements on seeds 0-11.
    for alts, want in ((1, 12), (2, 10)):
        hits = raw_hits = 0
        for seed in range(12):
            rng = np.random.default_rng(seed)
            s = random_set(rng, alts=alts)
            samples = rng.uniform(0, 1, size=(30, 4))
            start = np.full(4, 0.25)
            evi = edirl.structured_design(s, samples, 0.9, start, vi_tol=1e-10)
            raw = edirl.structured_design(s, samples, 0.9, start, vi_tol=1e-10, polish=False)
            ex = edirl.structured_design(s, samples, 0.9, start, method="exhaustive", vi_tol=1e-10)
            assert ex["members"] == (alts + 1) ** 4
            assert raw["regret"] - 1e-10 <= evi["regret"] <= ex["regret"] + 1e-8
            # The reported regret is the exact regret of the returned environment.
            again = edirl.bayesian_regret(evi["transitions"], samples, 0.9, start, vi_tol=1e-10)["regret"]
            assert again == pytest.approx(evi["regret"], abs=1e-8)
            hits += evi["regret"] >= ex["regret"] - 1e-8
            raw_hits += raw["regret"] >= ex["regret"] - 1e-8
        assert hits >= want and hits > raw_hits, (alts, hits, raw_hits)


def test_structured_errors_name_the_field():
    with pytest.raises(ValueError, match=r"^alternatives\[0\]\[0\]: expected an array of shape \[2, 3\]"):
        edirl.StructuredSet(stuck(), {0: [np.ones((3, 3)) / 3]})
    with pytest.raises(ValueError, match=r"^alternatives\[1\]\[0\]\[1\]: probabilities sum to 0.5"):
        edirl.StructuredSet(stuck(), {1: [np.array([[1.0, 0, 0], [0.5, 0, 0]])]})
    with pytest.raises(ValueError, match=r"^alternatives\[0\]\[0\]\[0\]\[1\]: NaN"):
        edirl.StructuredSet(stuck(), {0: [np.array([[0.0, np.nan, 1.0], [1.0, 0, 0]])]})
    with pytest.raises(ValueError, match=r"^alternatives: state 5 is out of range"):
        edirl.StructuredSet(stuck(), {5: [hub_block()]})
    with pytest.raises(ValueError, match=r"^alternatives: expected 3 lists"):
        edirl.StructuredSet(stuck(), [[hub_block()]])
    s = edirl.StructuredSet(stuck(), {0: [hub_block()]})
    with pytest.raises(ValueError, match=r"^choice\[0\]: choice 2 out of range"):
        s.compose([2, 0, 0])
    with pytest.raises(ValueError, match=r"^choice: expected 3 entries"):
        s.id_of([1, 0])
    with pytest.raises(ValueError, match=r"^choice\[1\]: -1 is not a non-negative integer"):
        s.compose([0, -1, 0])
    with pytest.raises(ValueError, match=r"unknown environment id `s9=1`"):
        s.parse_id("s9=1")
    with pytest.raises(ValueError, match=r'^method: unknown method "evi"'):
        edirl.structured_design(s, SAMPLES, 0.5, START, method="evi")
    with pytest.raises(ValueError, match=r"^limit: the set has 2 members, more than limit=1"):
        edirl.structured_design(s, SAMPLES, 0.5, START, method="exhaustive", limit=1)
    with pytest.raises(ValueError, match=r"^max_sweeps: "):
        edirl.structured_design(s, SAMPLES, 0.5, START, max_sweeps=0)
    with pytest.raises(ValueError, match=r"^tol: "):
        edirl.structured_design(s, SAMPLES, 0.5, START, tol=-1.0)
    with pytest.raises(ValueError, match=r"^vi_tol: "):
        edirl.structured_design(s, SAMPLES, 0.5, START, vi_tol=0.0)
    with pytest.raises(ValueError, match=r"^polish_evals: "):
        edirl.structured_design(s, SAMPLES, 0.5, START, polish_evals=0)
    with pytest.raises(ValueError, match=r"^samples: rewards have 2 states, the set has 3"):
        edirl.structured_design(s, [[0.0, 1.0]], 0.5, START)
    with pytest.raises(ValueError, match=r"^initial: expected 3 probabilities"):
        edirl.structured_design(s, SAMPLES, 0.5, [1.0, 0.0])
    with pytest.raises(ValueError, match=r"^gamma: "):
        edirl.structured_design(s, SAMPLES, 1.5, START)
