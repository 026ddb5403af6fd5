"""Shared trial corpora of the equality tests: the 587-trial protocol corpus run by a reference
and a candidate back-end, and trials in custom scenes."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

import oscar_kit as ok
from oscar_kit.bench.workloads import moving_networks, protocol_batch, random_networks
from oscar_kit.controller import Action, Observation, decode_action
from oscar_kit.reach.rules import ReachRules
from oscar_kit.rollout import BatchResult, RolloutBackend
from oscar_kit.rollout.base import TrialBatch

#: How ``equal`` compares a candidate's result with the reference's: it raises on a
#: difference, and may return the indices of trials it excuses (which must then be decided by
#: a near-tie, :func:`decided_by_a_tie`).
Equal = Callable[[BatchResult, BatchResult], "np.ndarray | None"]


def check_protocol_corpus(
    robot: ok.Oscar6,
    reference: RolloutBackend,
    candidate: RolloutBackend,
    mode: str,
    joint_limits: str,
    equal: Equal,
    sensors: str | None = None,
) -> None:
    """``equal(candidate's result, reference's)`` on the protocol corpus (seeds 0 and 1, 587
    trials each) with moving networks, on SANE's initial networks (which stop often) and on
    the shipped networks of ``mode``, all reading their own sensors or the layout ``sensors``
    (of the paper's 9 inputs); the corpus must end trials in every way. Every trial
    ``equal`` excuses must hold a near-tie in the reference's rollout."""

    def compare(w_in: np.ndarray, w_out: np.ndarray, trials: TrialBatch, rules: ReachRules) -> None:
        want = reference.run(w_in, w_out, trials, rules)
        excused = equal(candidate.run(w_in, w_out, trials, rules), want)
        for i in [] if excused is None else excused:
            one = (w_in, w_out) if w_in.ndim == 2 else (w_in[i], w_out[i])
            assert decided_by_a_tie(robot, *one, trials, int(i), rules), f"trial {i}"

    primary = ReachRules.primary(mode).replace(joint_limits=joint_limits)  # type: ignore[arg-type]
    layout = {} if sensors is None else {"sensors": sensors}
    primary = primary.replace(**layout)
    for seed in (0, 1):
        trials = protocol_batch(robot, seed=seed)
        assert len(trials) == 587
        w_in, w_out = moving_networks(np.random.default_rng(3 + seed), len(trials))
        compare(w_in, w_out, trials, primary)
        counts = reference.run(w_in, w_out, trials, primary).counts()
        # The corpus exercises every way a trial can end, or equality would prove little.
        assert counts["collision"] > 20 and counts["illegal"] > 20 and counts["max_moves"] > 20
    trials = protocol_batch(robot, seed=2)
    w_in, w_out = random_networks(np.random.default_rng(9), len(trials))
    assert reference.run(w_in, w_out, trials, primary).counts()["stopped"] > 50
    compare(w_in, w_out, trials, primary)
    for stage in ("primary", "secondary"):
        net = ok.load_pretrained(stage, mode=mode)
        rules = net.rules.replace(mode=mode, joint_limits=joint_limits, **layout)
        compare(net.w_in, net.w_out, trials, rules)


def equal_to_rounding(a: BatchResult, b: BatchResult) -> np.ndarray:
    """The stated tolerance of a compiled forward pass (the fused hand loop, the full-arm
    lock-step decisions): the same outcome and move count in every trial, and configurations
    within 1e-9 rad (its forward pass rounds differently, see the kernel), except in trials
    whose network decides on an activation within rounding of a threshold (returned;
    :func:`decided_by_a_tie` checks each), at most 1 in 200."""
    apart = (a.outcome != b.outcome) | (a.moves != b.moves)
    apart |= np.any(np.abs(a.final_q - b.final_q) > 1e-9, axis=1)
    assert apart.sum() <= len(apart) // 200, f"{apart.sum()} trials apart"
    keep = ~apart
    np.testing.assert_array_equal(a.outcome[keep], b.outcome[keep])
    np.testing.assert_array_equal(a.moves[keep], b.moves[keep])
    np.testing.assert_allclose(a.final_q[keep], b.final_q[keep], rtol=0, atol=1e-9)
    for f in ("score", "final_distance_cm", "start_distance_cm"):
        x, y = getattr(a, f)[keep], getattr(b, f)[keep]
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-7)
    return np.flatnonzero(apart)


#: An output activation this close to a decision threshold (a direction unit's 0, the
#: override's 0) is decided by rounding.
TIE = 1e-12


def decided_by_a_tie(
    robot: ok.Oscar6,
    w_in: np.ndarray,
    w_out: np.ndarray,
    trials: TrialBatch,
    i: int,
    rules: ReachRules,
) -> bool:
    """Whether trial ``i``, replayed step by step (the reference), takes a decision on an
    activation within :data:`TIE` of its threshold: a direction unit's sign with its joint
    moving, or the override. Two implementations that round differently may then part ways,
    however exact each of them is."""
    net = ok.ControllerNetwork.from_matrices(w_in, w_out)
    closest = [np.inf]

    def act(observation: Observation) -> Action:
        out = net.outputs(observation.vector)
        moving = out[1:6:2] * rules.step_limit_rad > 0.0
        gaps = np.abs(out[0:6:2])[moving]
        closest[0] = min(closest[0], abs(float(out[6])), *gaps.tolist())
        return decode_action(out, rules.step_limit_rad)

    task = ok.ReachTask(robot, ok.paper_scene(int(trials.placement[i])), rules=rules)
    task.rollout(act, trials.start_q[i], trials.target[i])
    return closest[0] < TIE


def scene_trials(
    robot: ok.Oscar6,
    scenes: Sequence[ok.Scene],
    rng: np.random.Generator,
    which: Sequence[int] | None = None,
    n_targets: int | None = None,
) -> TrialBatch:
    """Trials in scenes ``which`` (all if ``None``): the first ``n_targets`` test targets
    (all if ``None``) valid in each, with seeded full-arm starts."""
    targets = ok.paper_targets().test[:n_targets]
    placement, starts, goals = [], [], []
    for k in range(len(scenes)) if which is None else which:
        sampler = ok.ReachTask(robot, scenes[k], "full_arm")
        for target in targets:
            if sampler.valid_target(target):
                placement.append(k)
                starts.append(sampler.sample_start(rng))
                goals.append(target)
    return TrialBatch(np.array(placement), np.array(starts), np.array(goals))
