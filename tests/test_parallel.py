"""Process and Ray back-ends return exactly the batched results; evolution histories are
identical whichever back-end runs them. The Ray test starts a local two-CPU instance on
127.0.0.1 (no dashboard) and stops it."""

from __future__ import annotations

import os

import numpy as np
import pytest

import oscar_kit as ok
from oscar_kit.bench.workloads import moving_networks, protocol_batch
from oscar_kit.evolution import EvolutionConfig, EvolutionRun
from oscar_kit.reach import ReachRules
from oscar_kit.rollout import BatchedBackend, ProcessBackend, TrialBatch
from oscar_kit.rollout.parallel import MIN_SPLIT_TRIALS
from oscar_kit.sane import SANEParams

from .conftest import run_ray_script


@pytest.fixture(scope="module")
def workload(robot):
    trials = protocol_batch(robot, seed=1)
    trials = trials.take(np.arange(300))
    w_in, w_out = moving_networks(np.random.default_rng(4), len(trials))
    return w_in, w_out, trials


def _same(a, b) -> None:
    for field in ("outcome", "score", "final_distance_cm", "moves", "final_q"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def _reference(robot, workload, mode):
    w_in, w_out, trials = workload
    return BatchedBackend(robot).run(w_in, w_out, trials, mode=mode, step_limit_deg=5.0)


def _pid(backend) -> int:
    return os.getpid()


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_process_backend_equals_batched(robot, workload, mode) -> None:
    w_in, w_out, trials = workload
    assert len(trials) >= MIN_SPLIT_TRIALS
    with ProcessBackend(robot, workers=3) as backend:
        early = backend.run(w_in, w_out, trials, mode=mode, step_limit_deg=5.0)
        backend.wait_until_started()
        # Two other processes and this one each run a job once started.
        pids = backend.call(_pid, [(), (), ()])
        assert pids[-1] == os.getpid() and sorted(pids[:2]) == sorted(backend.worker_pids())
        result = backend.run(w_in, w_out, trials, mode=mode, step_limit_deg=5.0)
    reference = _reference(robot, workload, mode)
    _same(early, reference)
    _same(result, reference)
    counts = result.counts()
    assert counts["collision"] > 0 and counts["illegal"] > 0


_RAY_CHILD = """
import json, numpy as np, ray, oscar_kit as ok
import oscar_kit as ok
from oscar_kit.bench.workloads import moving_networks, protocol_batch
from oscar_kit.rollout import BatchedBackend, RayBackend
robot = ok.Oscar6()
trials = protocol_batch(robot, seed=1).take(np.arange(300))
w_in, w_out = moving_networks(np.random.default_rng(4), len(trials))
ref = BatchedBackend(robot).run(w_in, w_out, trials, mode="hand", step_limit_deg=5.0)
backend = RayBackend(robot, workers=2)
try:
    nodes = [n["NodeManagerAddress"] for n in ray.nodes()]
    gcs = ray.get_runtime_context().gcs_address
    got = backend.run(w_in, w_out, trials, mode="hand", step_limit_deg=5.0)
finally:
    backend.close()
same = all(np.array_equal(getattr(ref, f), getattr(got, f))
           for f in ("outcome", "score", "final_distance_cm", "moves", "final_q"))
print(json.dumps({"nodes": nodes, "gcs": gcs, "same": same, "down": not ray.is_initialized(),
                  "counts": got.counts()}))
"""


def test_ray_backend_on_a_local_two_cpu_instance(tmp_path) -> None:
    """A local Ray instance started by the test, in a network namespace whose only interface
    is the loopback (Ray binds to the node address, not to 127.0.0.1), stopped by the test."""
    result = run_ray_script(_RAY_CHILD, tmp_path, timeout=300)
    assert result["nodes"] == ["127.0.0.1"] and result["gcs"].startswith("127.0.0.1:")
    assert result["same"] and result["down"]
    assert result["counts"]["collision"] > 0


@pytest.mark.parametrize(
    "variant",
    [
        {"mode": "full_arm"},
        {"mode": "hand", "common_trials": True, "trials_per_network": 3},
        {"mode": "hand", "trials_per_network": 2, "stage": "secondary"},
    ],
)
def test_evolution_history_identical_across_backends(robot, tmp_path, variant) -> None:
    """The workers draw their share of each generation's trials themselves (and run them): the
    same history as one process, for paper, common and secondary-stage trials."""
    params = SANEParams(n_neurons=80, n_blueprints=21)  # 21: unequal shares of networks
    base = dict(generations=3, seed=5, params=params, final_protocol=False, **variant)
    if variant.get("stage") == "secondary":
        path = tmp_path / "primary.npz"
        primary = ok.load_pretrained("primary", "hand").save(path)
        base["primary_path"] = str(path)
        base["sensors"] = ok.ControllerNetwork.load(primary).layout.name  # read as evolved
    one = EvolutionRun(EvolutionConfig(**base), tmp_path / "a", robot=robot, progress=False).run()
    two = EvolutionRun(
        EvolutionConfig(**base, workers=2), tmp_path / "b", robot=robot, progress=False
    ).run()

    def strip(history):
        return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in history]

    assert strip(one.history) == strip(two.history)
    assert one.state.equals(two.state)


def test_empty_batch_on_every_backend(robot) -> None:
    """No trial to run (e.g. no primary handed over to the secondary) is an empty result."""
    empty = TrialBatch(np.zeros(0, np.int64), np.zeros((0, 6)), np.zeros((0, 3)))
    w_in, w_out = np.zeros((0, 16, 9)), np.zeros((0, 7, 16))
    with ProcessBackend(robot, workers=2) as backend:
        result = backend.run(w_in, w_out, empty, mode="full_arm", step_limit_deg=1.0)
    assert len(result) == 0 and result.final_q.shape == (0, 6)


def test_secondary_when_no_primary_hands_over(robot) -> None:
    from oscar_kit.rollout import run_secondary

    trials = protocol_batch(robot, seed=0).take(np.arange(10))
    # A primary that drives joint 2 at full speed and never stops: every trial is refused a
    # move (a joint limit, the floor or the box) before it could hand over.
    w_in = np.zeros((16, 9))
    w_out = np.zeros((7, 16))
    w_out[2, :], w_out[3, :], w_out[6, :] = 10.0, 10.0, -10.0
    with ProcessBackend(robot, workers=2) as backend:
        both = run_secondary(
            backend, (w_in, w_out), w_in, w_out, trials, ReachRules.secondary("full_arm")
        )
    assert not both.handed_over.any()
    assert np.all(both.secondary.score == 0.0)


def test_trial_batch_is_what_the_runner_uses(robot) -> None:
    trials = protocol_batch(robot, seed=0)
    assert isinstance(trials, TrialBatch) and len(trials) == 587


_RAY_FAULT_CHILD = """
import json, os, signal, sys, threading, time
import ray
from oscar_kit.evolution import EvolutionConfig, EvolutionRun
from oscar_kit.sane import SANEParams
out = sys.argv[1]
base = dict(generations=8, seed=5, params=SANEParams(n_neurons=80, n_blueprints=20),
            final_protocol=False, mode="full_arm")
ref = EvolutionRun(EvolutionConfig(**base), out + "/ref", progress=False).run()
run = EvolutionRun(EvolutionConfig(**base, workers=2, ray_address="local"), out + "/on_ray",
                   progress=False)
pids = run.backend.worker_pids()
done = []
def kill_one():
    # Mid-run: once the first generation is on the workers, kill one worker process.
    while not os.path.exists(out + "/on_ray/config.json"):
        time.sleep(0.01)
    time.sleep(0.3)
    os.kill(pids[0], signal.SIGKILL)
    done.append(pids[0])
threading.Thread(target=kill_one, daemon=True).start()
got = run.run()
strip = lambda h: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in h]
print(json.dumps({"killed": done, "same": strip(ref.history) == strip(got.history),
                  "down": not ray.is_initialized()}))
"""


def test_ray_worker_killed_mid_run_is_retried_to_the_same_history(tmp_path) -> None:
    """A Ray worker process killed during an evolution is restarted and its job retried; the
    history equals the one-process run's (local Ray on 127.0.0.1, stopped by the test)."""
    result = run_ray_script(_RAY_FAULT_CHILD, tmp_path, str(tmp_path))
    assert len(result["killed"]) == 1 and result["same"] and result["down"]
