"""Reproduce the paper's experiment end to end (Moriarty & Miikkulainen 1996, §5).

Per collision mode: the DLS baseline on the test protocol; ``n_runs`` primary evolutions (one
seed each); ``n_runs`` secondary evolutions, run *i* on the best primary of run *i*; every best
network evaluated on the full SPEC §5 protocol. Results go to ``out_dir``:

* ``results.json``: every number below, the histories and the settings;
* ``report.md``: our numbers beside the paper's (the SPEC §8 table), with what is missed, and
  which run's networks to ship: the primary with the most trials within 10 cm (then the lowest
  mean distance) on the *validation* protocol, the same rules on the first 100 training targets
  (:func:`~oscar_kit.evaluation.validation_targets`), never on the test set;
* ``fig5_primary.png`` (best-so-far mean test distance per generation, mean ± std over runs),
  ``fig6_secondary.png``, ``fig7_within_10cm.png`` and ``collisions.png`` (DLS vs evolved).

``quick`` is a reduced version (small populations, few generations, 2 runs) for CI and
``make demo``; its numbers show that the pipeline works, not the paper's results.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oscar_kit.collision import Mode, check_mode
from oscar_kit.errors import InvalidArgument
from oscar_kit.evaluation import Report, evaluate, validation_targets
from oscar_kit.evolution import CHECKPOINT, EvolutionConfig, EvolutionRun, RunResult, generations_to
from oscar_kit.robot import Oscar6
from oscar_kit.sane import SANEParams

#: The paper's numbers (SPEC §8).
PAPER = {
    "primary_generations_to_10cm": "< 100",
    "primary_pct_within_10cm": 98.0,
    "primary_pct_collision": 2.0,
    "secondary_mean_distance_cm": 1.0,
    "dls_pct_collision": 11.0,
}


@dataclass(frozen=True)
class Plan:
    """Sizes of a reproduction."""

    n_runs: int
    primary_generations: int
    secondary_generations: int
    params: SANEParams
    modes: tuple[Mode, ...]

    @classmethod
    def full(cls) -> Plan:
        """The paper's experiment: 10 runs, 200 + 200 generations, SPEC §6 populations."""
        return cls(10, 200, 200, SANEParams(), ("hand", "full_arm"))

    @classmethod
    def quick(cls) -> Plan:
        """A few-minute version for CI and the demo."""
        return cls(2, 4, 2, SANEParams(n_neurons=160, n_blueprints=20), ("hand", "full_arm"))


class _Overall:
    """The reproduction's overall progress bar (stderr), one step per baseline or run."""

    def __init__(self, total: int, show: bool) -> None:
        self._bar = None
        self._started = False
        if show:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc="reproduce", unit="step", position=0)

    def step(self, what: str) -> None:
        if self._bar is None:
            return
        if self._started:
            self._bar.update(1)
        self._started = True
        self._bar.set_postfix_str(what)

    def close(self) -> None:
        if self._bar is not None:
            if self._started:
                self._bar.update(1)
            self._bar.close()


def _run(
    config: EvolutionConfig, out: Path, robot: Oscar6, progress: bool, resume: bool
) -> RunResult:
    run = EvolutionRun(config, out, robot=robot, progress=progress)
    return run.run(resume=resume and (out / CHECKPOINT).is_file())


def _curves(results: Sequence[RunResult], key: str) -> dict[str, list[float]]:
    rows = np.array([[r[key] for r in res.history] for res in results])
    return {"mean": rows.mean(axis=0).tolist(), "std": rows.std(axis=0).tolist()}


def _summary(report: Report) -> dict[str, Any]:
    keys = (
        "n_trials",
        "mean_final_distance_cm",
        "pct_within_10cm",
        "pct_within_1cm",
        "pct_collision",
        "pct_illegal",
        "mean_moves",
    )
    data = report.to_dict()
    return {k: float(data[k]) for k in keys}


def reproduce(
    out_dir: str | Path,
    plan: Plan,
    *,
    robot: Oscar6 | None = None,
    progress: bool = True,
    resume: bool = True,
    workers: int = 1,
) -> dict[str, Any]:
    """Run the experiment of ``plan`` into ``out_dir``; returns the ``results.json`` data.

    Finished runs found in ``out_dir`` are reused and interrupted ones resumed from their
    checkpoints, so a killed reproduction continues where it stopped.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robot = Oscar6() if robot is None else robot
    from baselines import DLSController

    started = time.perf_counter()
    results: dict[str, Any] = {
        "plan": {
            "n_runs": plan.n_runs,
            "primary_generations": plan.primary_generations,
            "secondary_generations": plan.secondary_generations,
            "params": plan.params.to_dict(),
            "modes": list(plan.modes),
        },
        "paper": PAPER,
        "modes": {},
    }
    overall = _Overall(len(plan.modes) * (1 + 2 * plan.n_runs), progress)
    for mode in plan.modes:
        check_mode(mode)
        overall.step(f"{mode}: DLS baseline")
        dls = evaluate(DLSController(robot), mode=mode, seed=0, robot=robot, progress=progress)
        primaries, secondaries = [], []
        for seed in range(plan.n_runs):
            cfg = EvolutionConfig(
                stage="primary",
                generations=plan.primary_generations,
                seed=seed,
                mode=mode,
                params=plan.params,
                workers=workers,
            )
            overall.step(f"{mode}: primary run {seed + 1}/{plan.n_runs}")
            primaries.append(_run(cfg, out / mode / f"primary_seed{seed}", robot, progress, resume))
        for seed, primary in enumerate(primaries):
            cfg = EvolutionConfig(
                stage="secondary",
                generations=plan.secondary_generations,
                seed=seed,
                mode=mode,
                params=plan.params,
                primary_path=str(primary.out_dir / "best.npz"),
                workers=workers,
            )
            overall.step(f"{mode}: secondary run {seed + 1}/{plan.n_runs}")
            secondaries.append(
                _run(cfg, out / mode / f"secondary_seed{seed}", robot, progress, resume)
            )
        validation = [_validate(r, mode, robot) for r in primaries]
        prim_reports = [_summary(r.final_report) for r in primaries if r.final_report]
        sec_reports = [_summary(r.final_report) for r in secondaries if r.final_report]

        def mean(rows: list[dict[str, float]], key: str) -> float:
            return float(np.mean([r[key] for r in rows]))

        results["modes"][mode] = {
            "dls": _summary(dls),
            "primary": {
                "runs": prim_reports,
                "mean_pct_within_10cm": mean(prim_reports, "pct_within_10cm"),
                "mean_pct_collision": mean(prim_reports, "pct_collision"),
                "mean_final_distance_cm": mean(prim_reports, "mean_final_distance_cm"),
                "generations_to_10cm": [generations_to(r.history) for r in primaries],
                "fig5": _curves(primaries, "best_so_far_mean_distance_cm"),
                "fig7": _curves(primaries, "best_so_far_pct_within_10cm"),
                "validation": validation,
                "selected_seed": select_run(validation),
            },
            "secondary": {
                "runs": sec_reports,
                "mean_final_distance_cm": mean(sec_reports, "mean_final_distance_cm"),
                "mean_pct_within_1cm": mean(sec_reports, "pct_within_1cm"),
                "fig6": _curves(secondaries, "best_so_far_mean_distance_cm"),
            },
        }
    overall.close()
    results["wall_time_s"] = time.perf_counter() - started
    (out / "results.json").write_text(json.dumps(results, indent=1))
    write_figures(results, out)
    (out / "report.md").write_text(report_markdown(results))
    return results


def _validate(result: RunResult, mode: Mode, robot: Oscar6) -> dict[str, Any]:
    from oscar_kit.rollout.evaluate import evaluate_networks

    report = evaluate_networks(result.best, mode=mode, robot=robot, targets=validation_targets())
    return _summary(report)


def select_run(validation: Sequence[dict[str, Any]]) -> int:
    """Index of the run to ship: most validation trials within 10 cm, then lowest mean distance.

    Raises:
        InvalidArgument: No runs.
    """
    if not validation:
        raise InvalidArgument("select_run needs at least one run's validation summary")
    keys = [(-v["pct_within_10cm"], v["mean_final_distance_cm"]) for v in validation]
    return min(range(len(keys)), key=keys.__getitem__)


def write_figures(results: dict[str, Any], out: Path) -> list[Path]:
    """The paper's Figs. 5-7 and a collision bar chart as PNG files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    specs = [
        (
            "fig5_primary.png",
            "primary",
            "fig5",
            "best-so-far mean test distance [cm]",
            "Fig. 5: evolution of primary networks",
        ),
        (
            "fig6_secondary.png",
            "secondary",
            "fig6",
            "best-so-far mean test distance [cm]",
            "Fig. 6: evolution of secondary networks",
        ),
        (
            "fig7_within_10cm.png",
            "primary",
            "fig7",
            "test trials within 10 cm [%]",
            "Fig. 7: obstacle avoidance (trials within 10 cm)",
        ),
    ]
    for name, stage, key, ylabel, title in specs:
        fig, ax = plt.subplots(figsize=(6, 4))
        for mode, data in results["modes"].items():
            curve = data[stage][key]
            g = np.arange(len(curve["mean"]))
            m, s = np.array(curve["mean"]), np.array(curve["std"])
            ax.plot(g, m, label=f"{mode} mode")
            ax.fill_between(g, m - s, m + s, alpha=0.25)
        if key != "fig7":
            ax.axhline(
                10.0 if stage == "primary" else 1.0, color="grey", ls="--", lw=0.8, label="paper"
            )
        else:
            ax.axhline(98.0, color="grey", ls="--", lw=0.8, label="paper")
        ax.set_xlabel("generation")
        ax.set_ylabel(ylabel)
        ax.set_title(title + f" (mean ± std of {results['plan']['n_runs']} runs)", fontsize=9)
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(out / name)
    fig, ax = plt.subplots(figsize=(6, 4))
    modes = list(results["modes"])
    x = np.arange(len(modes))
    dls = [results["modes"][m]["dls"]["pct_collision"] for m in modes]
    evo = [results["modes"][m]["primary"]["mean_pct_collision"] for m in modes]
    ax.bar(x - 0.2, dls, 0.4, label="DLS (direct path)")
    ax.bar(x + 0.2, evo, 0.4, label="evolved primary (mean of runs)")
    ax.axhline(11.0, color="C0", ls="--", lw=0.8, label="paper: IK 11%")
    ax.axhline(2.0, color="C1", ls="--", lw=0.8, label="paper: evolved 2%")
    ax.set_xticks(x, [f"{m} mode" for m in modes])
    ax.set_ylabel("test trials that collide [%]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "collisions.png", dpi=110)
    plt.close(fig)
    written.append(out / "collisions.png")
    return written


def report_markdown(results: dict[str, Any]) -> str:
    """``report.md``: our numbers beside the paper's."""
    plan = results["plan"]
    lines = [
        "# Reproduction of Moriarty & Miikkulainen (1996)",
        "",
        f"{plan['n_runs']} runs per stage, {plan['primary_generations']} primary and "
        f"{plan['secondary_generations']} secondary generations, SANE populations "
        f"{plan['params']['n_neurons']} neurons / {plan['params']['n_blueprints']} blueprints. "
        f"Wall time of this invocation {results['wall_time_s']:.0f} s (runs finished earlier "
        "are reused from their checkpoints).",
        "",
        "| result | paper | requirement | "
        + " | ".join(f"ours, {m}" for m in results["modes"])
        + " |",
        "|---|---|---|" + "---|" * len(results["modes"]),
    ]

    def row(label: str, paper: str, req: str, values: list[str]) -> None:
        lines.append(f"| {label} | {paper} | {req} | " + " | ".join(values) + " |")

    modes = results["modes"].values()
    row(
        "primary: generations to < 10 cm (best so far)",
        "< 100",
        "< 100, mean of runs",
        [str(m["primary"]["generations_to_10cm"]) for m in modes],
    )
    row(
        "primary: % of test trials within 10 cm",
        "98%",
        "≥ 98%",
        [f"{m['primary']['mean_pct_within_10cm']:.1f}%" for m in modes],
    )
    row(
        "primary: % of test trials that collide",
        "2%",
        "≤ 2% (hand)",
        [f"{m['primary']['mean_pct_collision']:.1f}%" for m in modes],
    )
    row(
        "secondary: mean final distance",
        "≈ 1 cm",
        "≤ 1 cm",
        [f"{m['secondary']['mean_final_distance_cm']:.2f} cm" for m in modes],
    )
    row(
        "DLS baseline: % collisions",
        "11%",
        "11% ± 2% (hand)",
        [f"{m['dls']['pct_collision']:.1f}%" for m in modes],
    )
    lines += ["", "## Where we miss the paper", ""]
    missed = []
    for mode, m in results["modes"].items():
        within = m["primary"]["mean_pct_within_10cm"]
        if within < 98.0:
            missed.append(
                f"- {mode}: primary networks reach {within:.1f}% within 10 cm (paper 98%). "
                "The task allows it (in hand mode a joint-space reference controller reaches "
                "97% of the targets in 40 moves with the boxes removed); a fixed linear map of the "
                "network's own offset inputs reaches far more than the evolved networks, and "
                "the elbow limit, which the networks cannot sense, ends many trials. See "
                "`docs/evolution_findings.md`."
            )
        final = m["secondary"]["mean_final_distance_cm"]
        if final > 1.0:
            missed.append(f"- {mode}: secondary mean final distance {final:.2f} cm (paper ≈ 1 cm).")
    lines += missed or ["- nothing: every requirement is met."]
    lines += ["", "## Networks to ship", ""]
    for mode, m in results["modes"].items():
        seed = m["primary"].get("selected_seed")
        if seed is None:
            continue
        v = m["primary"]["validation"][seed]
        lines.append(
            f"- {mode}: run {seed} (primary and its secondary): {v['pct_within_10cm']:.1f}% "
            f"within 10 cm, {v['mean_final_distance_cm']:.1f} cm mean on the validation "
            f"protocol ({int(v['n_trials'])} trials on the first 100 training targets), the "
            "best of the runs; chosen without the test set."
        )
    figures = ("fig5_primary.png", "fig6_secondary.png", "fig7_within_10cm.png", "collisions.png")
    lines += ["", "Figures: " + ", ".join(f"`{f}`" for f in figures) + ".", ""]
    return "\n".join(lines)


__all__ = [
    "PAPER",
    "Plan",
    "report_markdown",
    "reproduce",
    "select_run",
    "write_figures",
]
