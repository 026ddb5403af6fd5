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
