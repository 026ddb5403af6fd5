"""The main job (``make demo`` / ``oscar-kit demo``): shipped controllers against the DLS
baseline (and, in hand mode, the joint-path and camera-linear yardsticks) on the test protocol,
a comparison table, a figure, and a saved meshcat page of a trial where the DLS baseline
collides and the evolved controller does not."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from oscar_kit.collision import MODES
from oscar_kit.controller import TwoStageController
from oscar_kit.evaluation import Report, evaluate
from oscar_kit.network import ControllerNetwork
from oscar_kit.pretrained import load_pretrained, pretrained_names, pretrained_two_stage
from oscar_kit.robot import Oscar6


def _row(name: str, report: Report) -> dict[str, Any]:
    return {
        "controller": name,
        "mode": report.mode,
        "trials": report.n_trials,
        "mean_final_distance_cm": report.mean_final_distance_cm,
        "pct_within_10cm": report.pct_within_10cm,
        "pct_within_1cm": report.pct_within_1cm,
        "pct_collision": report.pct_collision,
        "pct_illegal": report.pct_illegal,
    }


def _networks(controller: Any) -> tuple[ControllerNetwork, ControllerNetwork | None] | None:
    """The network (or the primary and secondary networks) a controller runs, if it is one."""
    if isinstance(controller, ControllerNetwork):
        return controller, None
    stages = (getattr(controller, "primary", None), getattr(controller, "secondary", None))
    if isinstance(controller, TwoStageController) and all(
        isinstance(n, ControllerNetwork) for n in stages
    ):
        return stages  # type: ignore[return-value]
    return None


def run_demo(out_dir: str | Path = "demo_output", *, progress: bool = True) -> dict[str, Any]:
    """Evaluate, tabulate, plot and save a page; returns what was written."""
    from baselines import CameraLinearController, DLSController, JointPathController
    from oscar_kit.rollout.evaluate import evaluate_networks

    out = Path(out_dir)
    from oscar_kit.files import check_output_dir

    out = check_output_dir(out)
    robot = Oscar6()
    shipped = set(pretrained_names())
    started = time.perf_counter()
    rows: list[dict[str, Any]] = []
    reports: dict[tuple[str, str], Report] = {}
    for mode in MODES:
        controllers: dict[str, Any] = {"dls": DLSController(robot)}
        if mode == "hand":
            # The two yardsticks that bracket the evolved networks (docs/evolution_findings.md).
            controllers["joint-path (yardstick)"] = JointPathController(robot)
            controllers["camera-linear (yardstick)"] = CameraLinearController(robot)
        if f"primary_{mode}" in shipped:
            controllers["evolved primary"] = load_pretrained("primary", mode)
        if f"primary_{mode}" in shipped and f"secondary_{mode}" in shipped:
            controllers["evolved primary+secondary"] = pretrained_two_stage(mode)
        for name, controller in controllers.items():
            two_stage = name.endswith("secondary")
            pair = _networks(controller)
            if pair is not None and (pair[1] is not None or mode != "hand"):
                # The batched protocol: the same trials and outcomes as evaluate's, distances
                # to rounding (tests/test_rollout_evaluate.py). The page below replays the hand
                # primary's episodes, so that one runs through evaluate.
                report = evaluate_networks(*pair, mode=mode, seed=0, robot=robot)
            else:
                report = evaluate(
                    controller,
                    mode=mode,
                    seed=0,
                    robot=robot,
                    keep_episodes=True,
                    max_moves=80 if two_stage else 40,
                    progress=progress,
                )
            reports[(name, mode)] = report
            rows.append(_row(name, report))
    table = _format_table(rows)
    figure = _figure(rows, out / "demo_comparison.png")
    page = _comparison_page(robot, reports, out / "dls_vs_evolved.html")
    result = {
        "table": rows,
        "figure": str(figure),
        "page": None if page is None else str(page),
        "wall_time_s": time.perf_counter() - started,
    }
    (out / "demo_results.json").write_text(json.dumps(result, indent=1))
    print(table)
    print(f"\nfigure: {figure}")
    if page is not None:
        print(f"meshcat page (DLS collides, the evolved controller does not): {page}")
    else:
        print("no trial found where DLS collides and the evolved controller does not")
    print(f"results: {out / 'demo_results.json'}  ({result['wall_time_s']:.0f} s)")
    return result


_COLUMNS = (
    ("controller", "controller", "27s"),
    ("mode", "mode", "9s"),
    ("trials", "trials", "6d"),
    ("mean_final_distance_cm", "mean cm", "8.2f"),
    ("pct_within_10cm", "<10cm %", "8.1f"),
    ("pct_within_1cm", "<1cm %", "7.1f"),
    ("pct_collision", "collide %", "9.1f"),
    ("pct_illegal", "illegal %", "9.1f"),
)


def _format_table(rows: list[dict[str, Any]]) -> str:
    def cell(text: str, fmt: str) -> str:
        width = fmt.split(".")[0].rstrip("dfs")
        return f"{text:{width}s}" if fmt.endswith("s") else f"{text:>{width}s}"

    head = " ".join(cell(label, fmt) for _, label, fmt in _COLUMNS)
    lines = ["Test protocol (design §5), seed 0", head, "-" * len(head)]
    for r in rows:
        lines.append(" ".join(f"{r[key]:{fmt}}" for key, _, fmt in _COLUMNS))
    return "\n".join(lines)


def _figure(rows: list[dict[str, Any]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    labels = [f"{r['controller']}\n({r['mode']})" for r in rows]
    x = np.arange(len(rows))
    axes[0].bar(x, [r["pct_collision"] for r in rows], color="C3")
    axes[0].set_ylabel("test trials that collide [%]")
    axes[1].bar(x, [r["pct_within_10cm"] for r in rows], color="C2")
    axes[1].set_ylabel("test trials within 10 cm [%]")
    for ax in axes:
        ax.set_xticks(x, labels, fontsize=6, rotation=30, ha="right")
    fig.suptitle("Baselines vs shipped evolved controllers", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _comparison_page(
    robot: Oscar6, reports: dict[tuple[str, str], Report], path: Path
) -> Path | None:
    """Save a page of the first hand-mode trial where DLS collides and the evolved does not."""
    dls = reports.get(("dls", "hand"))
    evolved = reports.get(("evolved primary", "hand"))
    if dls is None or evolved is None:
        return None
    best = None
    for a, b in zip(dls.episodes, evolved.episodes, strict=True):
        dls_hits = a.outcome == "collision" and b.outcome != "collision"
        if dls_hits and (best is None or b.final_distance_cm < best[1].final_distance_cm):
            best = (a, b)
    if best is None:
        return None
    from oscar_kit.viz import MeshcatViewer

    a, b = best
    with MeshcatViewer(robot, quiet=True) as viewer:
        viewer.play(
            [a, b],
            labels=["DLS baseline (direct path)", "evolved primary network"],
            move_duration_s=0.15,
            title=f"OSCAR-6, hand mode, placement {a.placement}: DLS collides, evolved does not",
        )
        viewer.save_html(path)
    return path


__all__ = ["run_demo"]
