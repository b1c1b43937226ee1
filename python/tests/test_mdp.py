"""Transitions, Mdp, solve and the Boltzmann policy: round trips, hand-computed values, named errors."""

import numpy as np
import pytest

import edirl


def two_state():
    """Action 0 stays, action 1 switches; r = (0, 1), gamma = 0.5."""
    t = np.zeros((2, 2, 2))
    t[0, 0, 0] = t[0, 1, 1] = t[1, 0, 1] = t[1, 1, 0] = 1.0
    return t


def test_dense_round_trip_and_storage():
    rng = np.random.default_rng(0)
    probs = rng.random((4, 3, 4))
    probs /= probs.sum(axis=2, keepdims=True)
    t = edirl.Transitions(probs)
    assert (t.n_states, t.n_actions, t.is_sparse) == (4, 3, False)
    np.testing.assert_array_equal(t.to_dense(), probs)
    m = edirl.Mdp(probs, np.arange(4.0), 0.9, np.full(4, 0.25))
    np.testing.assert_array_equal(m.transitions.to_dense(), probs)
    np.testing.assert_array_equal(m.reward, np.arange(4.0))
    np.testing.assert_array_equal(m.initial, np.full(4, 0.25))
    assert m.gamma == 0.9 and (m.n_states, m.n_actions) == (4, 3)


def test_sparse_and_deterministic_agree_with_dense():
    rows = [[[(0, 1.0)], [(1, 1.0)]], [[(1, 1.0)], [(0, 0.5), (0, 0.5)]]]
    s = edirl.Transitions.from_rows(rows)
    d = edirl.Transitions.deterministic([[0, 1], [1, 0]])
    assert s.is_sparse and d.is_sparse
    np.testing.assert_array_equal(s.to_dense(), two_state())
    np.testing.assert_array_equal(d.to_dense(), two_state())


def test_two_state_values_by_hand():
    # V*(1) = 1 / (1 - 0.5) = 2 (stay); V*(0) = 0 + 0.5 * 2 = 1 (switch).
    # Q(0, stay) = 0.5 * V(0) = 0.5, Q(0, switch) = 1, Q(1, stay) = 2, Q(1, switch) = 1 + 0.5 * 1 = 1.5.
    m = edirl.Mdp(two_state(), [0.0, 1.0], 0.5, [1.0, 0.0])
    sol = m.solve(tol=1e-12)
    assert sol.converged
    np.testing.assert_allclose(sol.values, [1.0, 2.0], atol=1e-10)
    np.testing.assert_allclose(sol.q, [[0.5, 1.0], [2.0, 1.5]], atol=1e-10)
    assert sol.policy.tolist() == [1, 0]
    assert sol.q.shape == (2, 2) and sol.policy.dtype == np.int64


def test_stochastic_chain_by_hand():
    # One action: from 0 stay w.p. 0.5 else go to the absorbing 1. r = (1, 0), gamma = 0.9: V(0) = 1 / 0.55.
    t = edirl.Transitions.from_rows([[[(0, 0.5), (1, 0.5)]], [[(1, 1.0)]]])
    sol = edirl.Mdp(t, [1.0, 0.0], 0.9, [1.0, 0.0]).solve(tol=1e-13)
    np.testing.assert_allclose(sol.values, [1.0 / 0.55, 0.0], atol=1e-10)


def test_boltzmann_policy_by_hand():
    m = edirl.Mdp(two_state(), [0.0, 1.0], 0.5, [1.0, 0.0])
    pi = m.boltzmann_policy(2.0)
    # State 0: Q = (0.5, 1.0), so pi(switch) = 1 / (1 + exp(-2 * 0.5)).
    p = 1.0 / (1.0 + np.exp(-1.0))
    np.testing.assert_allclose(pi, [[1 - p, p], [p, 1 - p]], atol=1e-9)
    np.testing.assert_allclose(m.boltzmann_policy(0.0), 0.5)


def error(fn, *args):
    with pytest.raises(ValueError) as e:
        fn(*args)
    return str(e.value)


@pytest.mark.parametrize(
    "probs, start",
    [
        (np.zeros((2, 2)), "transitions: expected an array of shape [S, A, S]"),
        (np.zeros((2, 1, 3)), "transitions: expected an array of shape [S, A, S]"),
        ("oops", "transitions: cannot be read as an array of numbers"),
        ([[[1.0, 0.0]], [[0.5]]], "transitions: cannot be read"),
    ],
)
def test_bad_shapes_name_the_field(probs, start):
    assert error(edirl.Transitions, probs).startswith(start)


def test_bad_entries_name_the_entry():
    t = two_state()
    t[1, 0, 1] = np.nan
    assert error(edirl.Transitions, t) == "transitions[1][0][1]: NaN is not a finite number"
    t = two_state()
    t[0, 1, 1] = 0.5
    assert error(edirl.Mdp, t, [0, 1], 0.5, [1, 0]).startswith("transitions[0][1]: probabilities sum to 0.5, not 1")
    t = two_state()
    t[1, 1] = [1.5, -0.5]
    assert error(edirl.Transitions, t) == "transitions[1][1][1]: probability -0.5 is negative"
    assert error(edirl.Transitions, np.zeros((0, 1, 0))).startswith("transitions: an MDP needs at least one state")


def test_sparse_and_deterministic_errors():
    assert error(edirl.Transitions.from_rows, [[[(2, 1.0)]], [[(1, 1.0)]]]) == (
        "transitions[0][0]: state 2 is out of range (the MDP has 2 states)"
    )
    assert error(edirl.Transitions.from_rows, [[[(-1, 1.0)]], [[(1, 1.0)]]]).startswith(
        "transitions[0][0]: state -1 is out of range"
    )
    assert error(edirl.Transitions.from_rows, [[[(0, 1.0)]], []]).startswith("transitions[1]: expected 1 actions")
    assert error(edirl.Transitions.from_rows, [[[(0, 0.3)]]]).startswith("transitions[0][0]: probabilities sum to 0.3")
    assert error(edirl.Transitions.from_rows, "x").startswith("transitions: expected rows[s][a]")
    assert error(edirl.Transitions.deterministic, [[0, 2], [1, 0]]) == "next[0][1]: 2 is not a state (the MDP has 2 states)"
    assert error(edirl.Transitions.deterministic, [[0, 0.5], [1, 0]]).startswith("next[0][1]: 0.5 is not a state")


def test_mdp_errors_name_the_field():
    t = two_state()
    assert error(edirl.Mdp, t, [0.0, 1.0, 2.0], 0.5, [1, 0]) == "reward: expected 2 values (one per state), found 3"
    assert error(edirl.Mdp, t, [0.0, np.inf], 0.5, [1, 0]) == "reward[1]: inf is not a finite number"
    assert error(edirl.Mdp, t, [[0.0, 1.0]], 0.5, [1, 0]).startswith("reward: expected a one-dimensional array")
    assert error(edirl.Mdp, t, [0, 1], 1.0, [1, 0]) == "gamma: discount 1 must lie in [0, 1)"
    assert error(edirl.Mdp, t, [0, 1], 0.5, [0.5, 0.4]).startswith("initial: probabilities sum to 0.9")
    assert error(edirl.Mdp, t, [0, 1], 0.5, [1.0]) == "initial: expected 2 probabilities, found 1"
    assert error(edirl.Mdp, t, [0, 1], 0.5, [1.5, -0.5]) == "initial[1]: probability -0.5 is negative"
    m = edirl.Mdp(t, [0, 1], 0.5, [1, 0])
    assert error(m.solve, -1.0).startswith("tol: must be positive")
    assert error(m.boltzmann_policy, np.nan).startswith("beta: must be finite")
