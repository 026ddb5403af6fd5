"""Shared trial corpora of the equality tests: the 587-trial protocol corpus run by a reference
and a candidate back-end, and trials in custom scenes."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

import oscar_kit as ok
from oscar_kit.bench.workloads import moving_networks, protocol_batch, random_networks
from oscar_kit.rollout import BatchResult, RolloutBackend
from oscar_kit.rollout.base import TrialBatch


def check_protocol_corpus(
    robot: ok.Oscar6,
    reference: RolloutBackend,
    candidate: RolloutBackend,
    mode: str,
    joint_limits: str,
    equal: Callable[[BatchResult, BatchResult], None],
) -> None:
    """``equal(candidate's result, reference's)`` on the protocol corpus (seeds 0 and 1, 587
    trials each) with moving networks, on SANE's initial networks (which stop often) and on
    the shipped networks of ``mode``; the corpus must end trials in every way."""
    for seed in (0, 1):
        trials = protocol_batch(robot, seed=seed)
        assert len(trials) == 587
        w_in, w_out = moving_networks(np.random.default_rng(3 + seed), len(trials))
        want = reference.run(w_in, w_out, trials, mode=mode, joint_limits=joint_limits)
        equal(candidate.run(w_in, w_out, trials, mode=mode, joint_limits=joint_limits), want)
        counts = want.counts()
        # The corpus exercises every way a trial can end, or equality would prove little.
        assert counts["collision"] > 20 and counts["illegal"] > 20 and counts["max_moves"] > 20
    trials = protocol_batch(robot, seed=2)
    w_in, w_out = random_networks(np.random.default_rng(9), len(trials))
    want = reference.run(w_in, w_out, trials, mode=mode, joint_limits=joint_limits)
    assert want.counts()["stopped"] > 50
    equal(candidate.run(w_in, w_out, trials, mode=mode, joint_limits=joint_limits), want)
    for stage in ("primary", "secondary"):
        net = ok.load_pretrained(stage, mode=mode)
        rules = net.rules.replace(mode=mode, joint_limits=joint_limits)
        equal(
            candidate.run(net.w_in, net.w_out, trials, rules),
            reference.run(net.w_in, net.w_out, trials, rules),
        )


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
