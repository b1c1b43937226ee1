"""Ctrl-C stops long calls: KeyboardInterrupt within moments, nothing half-recorded, and a rerun completes."""

import json
import os
import signal
import threading
import time

import pytest

import edirl


def hub():
    return edirl.Transitions.deterministic([[1, 2], [1, 1], [2, 2]])


def interrupt_after(seconds):
    """SIGINT to this process after `seconds` (as Ctrl-C in a terminal would send)."""
    t = threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT))
    t.start()
    return t


def test_ctrl_c_stops_a_long_birl_run_and_the_next_call_runs_normally():
    m = edirl.Mdp(hub(), [0.0, 1.0, 0.0], 0.9, [1.0, 0.0, 0.0])
    trajs = edirl.demonstrate(m, 5.0, 3, 4, seed=1)
    timer = interrupt_after(0.5)
    # A backstop: should the first interrupt be lost, a second one ends the call, and the elapsed time below
    # fails the test instead of a run of hours. thin keeps a lost interrupt from filling memory meanwhile.
    backstop = interrupt_after(40.0)
    # Should both be lost, end the test process rather than let CI hang for hours.
    def give_up():
        print("test_interrupt: two interrupts were lost; exiting", flush=True)
        os._exit(3)

    last_resort = threading.Timer(90.0, give_up)
    last_resort.start()
    start = time.monotonic()
    try:
        # 10^9 steps would take hours; the interrupt must end it at once.
        with pytest.raises(KeyboardInterrupt):
            edirl.birl(trajs, hub(), 0.9, beta=5.0, burn_in=0, steps=1_000_000_000, thin=1000, chains=2, seed=1)
        elapsed = time.monotonic() - start
        timer.join()
    finally:
        backstop.cancel()
        last_resort.cancel()
    assert elapsed < 30, f"the first interrupt was lost: the call ran {elapsed:.1f} s"
    # The flag was cleared: an ordinary call afterwards is not interrupted and gives the usual result.
    a = edirl.birl(trajs, hub(), 0.9, beta=5.0, burn_in=100, steps=200, chains=2, seed=1)
    b = edirl.birl(trajs, hub(), 0.9, beta=5.0, burn_in=100, steps=200, chains=2, seed=1)
    assert a.samples.shape == b.samples.shape and (a.samples == b.samples).all()


def test_ctrl_c_stops_a_continuous_experiment_that_a_rerun_then_completes(tmp_path):
    args = dict(task="maze", methods="ed,dr,airl", seeds=1, profile="tiny", jobs=2, quiet=True)
    reference = edirl.continuous_experiment(tmp_path / "whole", **args)

    out = tmp_path / "cut"
    timer = interrupt_after(1.0)
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        edirl.continuous_experiment(out, **args)
    elapsed = time.monotonic() - start
    timer.join()
    units = out / "units" / "units"
    done = [p for p in units.glob("*/done.json")]
    failed = [p for p in units.glob("*/failed.json")]
    assert not failed, "a unit cut short must leave no failure record"
    report = out / "report.json"
    if report.exists():
        # The interrupt came during the evaluations: the report is partial, and says so.
        with open(report) as f:
            partial = json.load(f)
        assert partial["stopped"] and partial["incomplete"], partial
    # Interrupted part-way: some units finished and stay done, not all of them.
    whole = len(list((tmp_path / "whole" / "units" / "units").glob("*/done.json")))
    assert 0 < len(done) < whole, (len(done), whole, elapsed)

    again = edirl.continuous_experiment(out, **args)
    assert again["rows"] == reference["rows"]
    with open(out / "report.json") as f:
        assert json.load(f)["rows"] == reference["rows"]
