"""The OMPL planner baseline: it sees the scene, so it collides less than the blind DLS."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import oscar_kit as ok
from baselines import DLSController, make_baseline
from oscar_kit.evaluation import protocol_trials
from oscar_kit.ik import ElbowArmIK

pytest.importorskip("ompl")

from baselines.planner import PlannerController


def _trials(robot, placements=(1, 4, 9), per=8):
    out = []
    for k in placements:
        scene = ok.paper_scene(k)
        trials, _ = protocol_trials(robot, 0, placements=[k], scenes=[scene])
        out += [(scene, t) for t in trials[:per]]
    return out


def test_planner_reaches_without_collisions_where_it_finds_a_path(robot) -> None:
    planner = make_baseline("planner", robot)
    assert isinstance(planner, PlannerController)
    dls = DLSController(robot)
    counts = {"planner": 0, "dls": 0}
    reached = 0
    for scene, t in _trials(robot):
        task = ok.ReachTask(robot, scene, "full_arm")
        ep = task.rollout(planner, t.start_q, t.target)
        record = planner.history[-1]
        if record["solved"]:
            # The path ends on an IK solution of the target: within a millimetre.
            assert ep.outcome in ("stopped", "collision") and ep.moves == record["moves"]
            reached += ep.outcome == "stopped" and ep.final_distance_cm < 0.1
        else:
            assert ep.moves == 0 and ep.outcome == "stopped"
        counts["planner"] += ep.outcome == "collision"
        counts["dls"] += task.rollout(dls, t.start_q, t.target).outcome == "collision"
    assert reached >= 15
    assert counts["dls"] >= 3 and counts["planner"] <= counts["dls"] // 3


def test_paths_are_cut_into_legal_moves(robot) -> None:
    planner = PlannerController(robot, step_limit_deg=5.0)
    path = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.05], [0.3, 0.1, 0.05]])
    moves = planner._cut(path)
    steps = np.diff(np.vstack([path[:1], moves]), axis=0)
    assert np.max(np.abs(steps)) <= np.radians(5.0) * (1 + 1e-12)
    np.testing.assert_allclose(moves[-1], path[-1])


def test_same_seed_same_paths_in_fresh_processes(tmp_path) -> None:
    script = textwrap.dedent(
        """
        import json, sys
        import oscar_kit as ok
        from baselines.planner import PlannerController
        from oscar_kit.evaluation import protocol_trials
        robot = ok.Oscar6()
        planner = PlannerController(robot, seed=3)
        scene = ok.paper_scene(4)
        task = ok.ReachTask(robot, scene, "full_arm")
        trials, _ = protocol_trials(robot, 0, placements=[4], scenes=[scene])
        q = [task.rollout(planner, t.start_q, t.target).q.tolist() for t in trials[:4]]
        print(json.dumps(q))
        """
    )
    runs = [
        subprocess.run(
            [sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True
        )
        for _ in range(2)
    ]
    assert json.loads(runs[0].stdout) == json.loads(runs[1].stdout)
    assert "leaked" not in runs[0].stderr  # OMPL's objects are released after each plan


def test_a_second_seed_in_one_process_is_refused(robot) -> None:
    from baselines import planner as module

    seed = module._SEED[0] if module._SEED else 0
    PlannerController(robot, seed=seed)
    with pytest.raises(ok.OscarError, match="process-wide"):
        PlannerController(robot, seed=seed + 1)


def test_planner_plans_against_the_tasks_collision_mode(robot) -> None:
    """In the paper's hand mode only the hand counts: every trial is solved and reached."""
    planner = PlannerController(robot)
    for scene, t in _trials(robot, placements=(4,), per=6):
        task = ok.ReachTask(robot, scene, "hand")
        ep = task.rollout(planner, t.start_q, t.target)
        assert planner.history[-1]["solved"] == 1.0
        assert ep.outcome == "stopped" and ep.final_distance_cm < 0.1
    modes = {checker.mode for checker in planner._checkers.values()}
    assert modes == {"hand"}
    assert PlannerController(robot, collision_mode="full_arm").collision_mode == "full_arm"
    with pytest.raises(ok.OscarError, match="mode"):
        PlannerController(robot, collision_mode="arm")


def _blocked_trial(robot, placement=4):
    """The first protocol trial of ``placement`` whose target no free configuration reaches
    in full-arm mode, but a point within 10 cm does."""
    from baselines.planner import free_goals

    scene = ok.paper_scene(placement)
    checker = ok.CollisionChecker(robot, scene, mode="full_arm")
    trials, _ = protocol_trials(robot, 0, placements=[placement], scenes=[scene])
    for t in trials:
        goals, distance = free_goals(robot, checker, t.target, t.start_q)
        if 0.0 < distance <= 0.10:
            return scene, checker, t, goals, distance
    raise AssertionError("placement 4 has blocked trials on the test protocol")


def test_free_goals_are_free_and_as_near_as_their_shell(robot) -> None:
    from baselines.planner import free_goals, sphere_directions

    units = sphere_directions(50)
    np.testing.assert_allclose(np.linalg.norm(units, axis=1), 1.0)
    assert abs(units.mean(axis=0)).max() < 0.02  # spread over the whole sphere
    _, checker, t, goals, distance = _blocked_trial(robot)
    ik = ElbowArmIK(robot)
    # Every IK solution of the target itself touches something: that is why it is blocked.
    assert len(ik.solutions(t.target)) > 0
    assert all(checker.in_collision(robot.full_q(q, t.start_q)) for q in ik.solutions(t.target))
    for q in goals:
        full = robot.full_q(q, t.start_q)
        assert robot.within_limits(full) and not checker.in_collision(full)
        # The goal's hand lies on the shell it was found on (the closed form's FK).
        assert abs(np.linalg.norm(ik.forward(q) - t.target) - distance) < 1e-9
    # Nothing on a nearer shell is free: the search did not skip one.
    nearer = free_goals(robot, checker, t.target, t.start_q, near_m=distance - 0.004)
    assert nearer[1] == np.inf and len(nearer[0]) == 0


def test_a_blocked_target_is_approached_as_near_as_the_scene_allows(robot) -> None:
    scene, _, t, _, distance = _blocked_trial(robot)
    task = ok.ReachTask(robot, scene, "full_arm")
    planner = PlannerController(robot)
    ep = task.rollout(planner, t.start_q, t.target)
    record = planner.history[-1]
    assert record["solved"] == 1.0 and record["no_goal"] == 0.0
    assert record["goal_distance_cm"] == pytest.approx(100 * distance)
    assert ep.outcome == "stopped" and ep.final_distance_cm == pytest.approx(100 * distance)
    # Without the fallback the planner has no goal and stays at its start.
    strict = PlannerController(robot, near_cm=0.0)
    ep = task.rollout(strict, t.start_q, t.target)
    assert strict.history[-1]["no_goal"] == 1.0 and ep.moves == 0
    assert strict.history[-1]["goal_distance_cm"] == np.inf
    for bad in (-1.0, float("nan"), "10"):
        with pytest.raises(ok.OscarError, match="near_cm"):
            PlannerController(robot, near_cm=bad)


def test_a_path_longer_than_the_trial_allows_is_planned_again(robot) -> None:
    scene, t = _trials(robot, placements=(1,), per=1)[0]
    planner = PlannerController(robot, attempts=3)
    roomy = ok.ReachTask(robot, scene, "full_arm")
    roomy.rollout(planner, t.start_q, t.target)
    assert planner.history[-1]["attempts"] == 1.0  # the first path fits in 40 moves
    tight = ok.ReachTask(robot, scene, "full_arm", max_moves=2)
    ep = tight.rollout(planner, t.start_q, t.target)
    record = planner.history[-1]
    assert record["attempts"] == 3.0 and record["moves"] > 2 and ep.outcome == "max_moves"
    for bad in (0, 1.5, True):
        with pytest.raises(ok.OscarError, match="attempts"):
            PlannerController(robot, attempts=bad)


def test_a_path_that_grazes_between_ompls_checks_is_not_executed(robot) -> None:
    """OMPL checks an edge every ``resolution_deg``; at 25° it misses contacts the task's
    sub-steps find. Those paths are refused and planned again, so none is executed."""
    coarse = PlannerController(robot, resolution_deg=25.0, attempts=8)
    hits = 0
    for scene, t in _trials(robot, placements=(4, 9), per=10):
        ep = ok.ReachTask(robot, scene, "full_arm").rollout(coarse, t.start_q, t.target)
        hits += ep.outcome == "collision"
    assert sum(r["rejected"] for r in coarse.history) >= 1
    assert hits == 0
