"""Reproduce the paper's experiment end to end (Moriarty & Miikkulainen 1996, §5), per recipe.

For each recipe (:mod:`oscar_kit.recipes`: ``paper``, the paper's own, and ``default``, the
toolkit's best) and collision mode: ``n_runs`` primary evolutions (one seed each); ``n_runs``
secondary evolutions, run *i* on the best primary of run *i*; every best network evaluated on
the full test protocol (``docs/design.md``); and once per mode the DLS baseline. The runs go
through :func:`oscar_kit.sweep.run_specs`, so ``workers`` of them run at once. Results go to
``out_dir``:

* ``results.json``: every number below, the histories' curves and the settings;
* ``report.md``: both recipes' numbers beside the paper's, with what is missed, and which run's
  networks to ship: the primary with the most trials within 10 cm (then the lowest mean
  distance) on the *validation* protocol, the same rules on the first 100 training targets
  (:func:`~oscar_kit.evaluation.validation_targets`), never on the test set;
* per recipe, ``fig5_primary_<recipe>.png`` (best-so-far mean test distance per generation,
  mean ± std over runs), ``fig6_secondary_<recipe>.png``, ``fig7_within_10cm_<recipe>.png``;
  and ``collisions.png`` (DLS vs each recipe's evolved primaries).

``quick`` is a reduced version (small populations, few generations, 2 runs) for CI and
``make demo``; its numbers show that the pipeline works, not the paper's results.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oscar_kit.collision import Mode, check_mode
from oscar_kit.errors import InvalidArgument
from oscar_kit.evaluation import Report, evaluate, validation_targets
from oscar_kit.evolution import EvolutionConfig, generations_to, package_versions
from oscar_kit.network import ControllerNetwork
from oscar_kit.recipes import get_recipe
from oscar_kit.robot import Oscar6
from oscar_kit.scene import Scene

#: The paper's numbers (design §8).
PAPER = {
    "primary_generations_to_10cm": "< 100",
    "primary_pct_within_10cm": 98.0,
    "primary_pct_collision": 2.0,
    "secondary_mean_distance_cm": 1.0,
    "dls_pct_collision": 11.0,
}


@dataclass(frozen=True)
class Plan:
    """Sizes of a reproduction.

    Attributes:
        n_runs: Runs (seeds) per recipe, stage and mode.
        recipes: Names of :data:`oscar_kit.recipes.RECIPES` to run.
        modes: Collision modes.
        overrides: Settings over every recipe's (``quick`` shrinks populations and
            generations); ``{}`` runs the recipes as they are.
    """

    n_runs: int
    recipes: tuple[str, ...]
    modes: tuple[Mode, ...]
    overrides: dict[str, Any]
    #: At most this many polish (and reflex) generations where a recipe has them (``None``:
    #: as it says); the overrides' ``polish_*`` sizes apply only there too, since none of them
    #: turns a polish on.
    polish_cap: int | None = None

    @classmethod
    def full(cls) -> Plan:
        """The paper's experiment: 10 runs per recipe, stage and mode, recipes as they are."""
        return cls(10, ("paper", "default"), ("hand", "full_arm"), {})

    @classmethod
    def quick(cls) -> Plan:
        """A few-minute version for CI and the demo."""
        small = {
            "params": {"n_neurons": 160, "n_blueprints": 20},
            "generations": 3,
            "polish_trials": 10,
            "polish_popsize": 4,
            "polish_select_trials": 20,
            "polish_select_every": 2,
        }
        return cls(2, ("paper", "default"), ("hand", "full_arm"), small, polish_cap=4)

    def config(self, recipe: str, **settings: Any) -> EvolutionConfig:
        """One run's settings: the recipe's, then this plan's overrides, then ``settings``
        (and the polish and reflex capped at :attr:`polish_cap` generations)."""
        from oscar_kit.sweep import merge_settings

        cfg = get_recipe(recipe).config(**merge_settings(self.overrides, settings))
        if self.polish_cap is not None:
            capped: dict[str, Any] = {
                name: self.polish_cap
                for name in ("polish_generations", "reflex_generations")
                if getattr(cfg, name) > self.polish_cap
            }
            cfg = dataclasses.replace(cfg, **capped)
        return cfg


def _curves(histories: Sequence[Sequence[dict[str, float]]], key: str) -> dict[str, list[float]]:
    n = min(len(h) for h in histories)
    rows = np.array([[r[key] for r in h[:n]] for h in histories])
    return {"mean": rows.mean(axis=0).tolist(), "std": rows.std(axis=0).tolist()}


def _summary(report: Report | dict[str, Any]) -> dict[str, Any]:
    keys = (
        "n_trials",
        "mean_final_distance_cm",
        "pct_within_10cm",
        "pct_within_1cm",
        "pct_collision",
        "pct_illegal",
        "mean_moves",
    )
    data = report.to_dict() if isinstance(report, Report) else report
    return {k: float(data[k]) for k in keys}


def _mean_std(rows: Sequence[dict[str, Any]], key: str) -> dict[str, float]:
    values = np.array([float(r[key]) for r in rows], dtype=np.float64)
    values = values[np.isfinite(values)]
    if not len(values):
        return {"mean": math.nan, "std": math.nan}
    return {
        "mean": float(values.mean()),
        "std": float(values.std(ddof=1)) if len(values) > 1 else 0.0,
    }


def reproduce(
    out_dir: str | Path,
    plan: Plan,
    *,
    robot: Oscar6 | None = None,
    progress: bool = True,
    workers: int = 1,
) -> dict[str, Any]:
    """Run the experiment of ``plan`` into ``out_dir``; returns the ``results.json`` data.

    Finished runs found in ``out_dir`` are reused and interrupted ones resumed from their
    checkpoints, so a killed reproduction continues where it stopped. ``workers`` runs execute
    at once (local processes).
    """
    from baselines import DLSController
    from oscar_kit.rollout.evaluate import two_stage_precision
    from oscar_kit.sweep import RunSpec, run_specs

    out = Path(out_dir)
    from oscar_kit.files import check_output_dir

    out = check_output_dir(out)
    robot = Oscar6() if robot is None else robot
    started = time.perf_counter()
    for recipe in plan.recipes:
        get_recipe(recipe)
    for mode in plan.modes:
        check_mode(mode)
    results: dict[str, Any] = {
        "plan": {
            "n_runs": plan.n_runs,
            "recipes": list(plan.recipes),
            "modes": list(plan.modes),
            "overrides": plan.overrides,
            "polish_cap": plan.polish_cap,
        },
        "packages": package_versions(),
        "paper": PAPER,
        "dls": {},
        "recipes": {},
    }
    # A generated benchmark: runs train on its training scenes; every protocol number is on
    # its held-out test scenes, and the validation protocol on its training scenes.
    scene_name = str(plan.overrides.get("scenes", "paper"))
    test_scenes = train_scenes = None
    if scene_name != "paper":
        from oscar_kit.scene_gen import load_benchmark

        benchmark = load_benchmark(scene_name)
        test_scenes, train_scenes = list(benchmark.test), list(benchmark.train)
    results["plan"]["scenes"] = scene_name
    for mode in plan.modes:
        results["dls"][mode] = _summary(
            evaluate(
                DLSController(robot),
                mode=mode,
                seed=0,
                robot=robot,
                progress=progress,
                scenes=test_scenes,
            )
        )
    cells = [(r, m) for r in plan.recipes for m in plan.modes]
    primaries = [
        RunSpec(
            f"{recipe}/{mode}/primary",
            seed,
            plan.config(recipe, mode=mode, seed=seed, stage="primary", workers=1),
            out / recipe / mode / f"primary_seed{seed}",
            f"oscar-kit reproduce (recipe {recipe}, {mode} mode, primary, --seed {seed})",
        )
        for recipe, mode in cells
        for seed in range(plan.n_runs)
    ]
    primary_results = run_specs(primaries, workers=workers, progress=progress, desc="primaries")
    secondaries = [
        RunSpec(
            f"{p.config.mode}/secondary",
            p.seed,
            plan.config(
                p.variant.split("/")[0],
                mode=p.config.mode,
                seed=p.seed,
                stage="secondary",
                primary_path=str(p.out_dir / "best.npz"),
                workers=1,
            ),
            p.out_dir.parent / f"secondary_seed{p.seed}",
            p.command.replace("primary", "secondary"),
        )
        for p in primaries
    ]
    secondary_results = run_specs(
        secondaries, workers=workers, progress=progress, desc="secondaries"
    )
    for recipe, mode in cells:
        rows = [i for i, p in enumerate(primaries) if p.variant == f"{recipe}/{mode}/primary"]
        prim = [primary_results[i] for i in rows]
        sec = [secondary_results[i] for i in rows]
        validation, precision = [], []
        for i in rows:
            best = ControllerNetwork.load(primaries[i].out_dir / "best.npz")
            second = ControllerNetwork.load(secondaries[i].out_dir / "best.npz")
            validation.append(_validate(best, mode, robot, train_scenes))
            precision.append(
                two_stage_precision(best, second, mode=mode, robot=robot, scenes=test_scenes)
            )
        prim_rows = [_summary(r["row"]) for r in prim]
        sec_rows = [_summary(r["row"]) for r in sec]
        cell = results["recipes"].setdefault(
            recipe,
            {"settings": plan.config(recipe).to_dict(), "knobs": _knobs(recipe), "modes": {}},
        )
        cell["modes"][mode] = {
            "primary": {
                "runs": prim_rows,
                "pct_within_10cm": _mean_std(prim_rows, "pct_within_10cm"),
                "pct_collision": _mean_std(prim_rows, "pct_collision"),
                "mean_final_distance_cm": _mean_std(prim_rows, "mean_final_distance_cm"),
                "generations_to_10cm": [generations_to(r["history"]) for r in prim],
                "best_so_far_at_100_cm": _mean_std(
                    [r["row"] for r in prim], "best_so_far_at_100_cm"
                ),
                "wall_time_s": _mean_std([r["row"] for r in prim], "wall_time_s"),
                "trials_used": _mean_std([r["row"] for r in prim], "trials_used"),
                "fig5": _curves([r["history"] for r in prim], "best_so_far_mean_distance_cm"),
                "fig7": _curves([r["history"] for r in prim], "best_so_far_pct_within_10cm"),
                "validation": validation,
                "selected_seed": select_run(validation),
            },
            "secondary": {
                "runs": sec_rows,
                "mean_final_distance_cm": _mean_std(sec_rows, "mean_final_distance_cm"),
                "pct_within_1cm": _mean_std(sec_rows, "pct_within_1cm"),
                "precision": precision,
                "mean_final_distance_cm_where_primary_within_10cm": _mean_std(
                    precision, "mean_final_distance_cm_where_primary_within_10cm"
                ),
                "wall_time_s": _mean_std([r["row"] for r in sec], "wall_time_s"),
                "fig6": _curves([r["history"] for r in sec], "best_so_far_mean_distance_cm"),
            },
        }
    results["wall_time_s"] = time.perf_counter() - started
    (out / "results.json").write_text(json.dumps(results, indent=1))
    write_figures(results, out)
    (out / "report.md").write_text(report_markdown(results))
    return results


def _knobs(recipe: str) -> list[dict[str, Any]]:
    """The recipe's knobs, then its per-stage or per-mode ones (named ``knob (where)``)."""
    r = get_recipe(recipe)
    rows = [{"name": k.name, "value": k.value, "label": k.label, "why": k.why} for k in r.knobs]
    for where, knobs in r.stage_knobs:
        rows += [
            {"name": f"{k.name} ({where})", "value": k.value, "label": k.label, "why": k.why}
            for k in knobs
        ]
    return rows


def _validate(
    net: ControllerNetwork, mode: Mode, robot: Oscar6, scenes: Sequence[Scene] | None = None
) -> dict[str, Any]:
    """The validation protocol (training targets; on ``scenes`` if given, else the paper's
    placements)."""
    from oscar_kit.rollout.evaluate import evaluate_networks

    report = evaluate_networks(
        net, mode=mode, robot=robot, targets=validation_targets(), scenes=scenes
    )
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
    """The paper's Figs. 5-7 per recipe and a collision bar chart, as PNG files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    specs = [
        ("fig5_primary", "primary", "fig5", "best-so-far mean test distance [cm]", "Fig. 5"),
        ("fig6_secondary", "secondary", "fig6", "best-so-far mean test distance [cm]", "Fig. 6"),
        ("fig7_within_10cm", "primary", "fig7", "test trials within 10 cm [%]", "Fig. 7"),
    ]
    n_runs = results["plan"]["n_runs"]
    for recipe, data in results["recipes"].items():
        for name, stage, key, ylabel, title in specs:
            fig, ax = plt.subplots(figsize=(6, 4))
            for mode, cell in data["modes"].items():
                curve = cell[stage][key]
                g = np.arange(len(curve["mean"]))
                m, sd = np.array(curve["mean"]), np.array(curve["std"])
                ax.plot(g, m, label=f"{mode} mode")
                ax.fill_between(g, m - sd, m + sd, alpha=0.25)
            paper = {"fig5": 10.0, "fig6": 1.0, "fig7": 98.0}[key]
            ax.axhline(paper, color="grey", ls="--", lw=0.8, label="paper")
            ax.set_xlabel("generation")
            ax.set_ylabel(ylabel)
            ax.set_title(f"{title}, recipe '{recipe}' (mean ± std of {n_runs} runs)", fontsize=9)
            ax.legend()
            fig.tight_layout()
            path = out / f"{name}_{recipe}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            written.append(path)
    fig, ax = plt.subplots(figsize=(6, 4))
    modes = list(results["dls"])
    x = np.arange(len(modes))
    bars = [("DLS (direct path)", [results["dls"][m]["pct_collision"] for m in modes])]
    for recipe, data in results["recipes"].items():
        bars.append(
            (
                f"evolved, recipe '{recipe}'",
                [data["modes"][m]["primary"]["pct_collision"]["mean"] for m in modes],
            )
        )
    width = 0.8 / len(bars)
    for i, (label, values) in enumerate(bars):
        ax.bar(x - 0.4 + width * (i + 0.5), values, width, label=label)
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


def _pm(stat: dict[str, float], unit: str = "%", digits: int = 1) -> str:
    if not math.isfinite(stat["mean"]):
        return "n/a"
    return f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}{unit}"


def report_markdown(results: dict[str, Any]) -> str:
    """``report.md``: both recipes' numbers beside the paper's."""
    plan = results["plan"]
    recipes = results["recipes"]
    cols = [(r, m) for r in recipes for m in plan["modes"]]
    lines = [
        "# Reproduction of Moriarty & Miikkulainen (1996)",
        "",
        f"{plan['n_runs']} runs per recipe, stage and mode (mean ± standard deviation over "
        "runs; every number on the full test protocol). Recipes: "
        + "; ".join(f"`{r}` ({get_recipe(r).summary})" for r in recipes)
        + (f" Plan overrides: `{json.dumps(plan['overrides'])}`." if plan["overrides"] else "")
        + (
            f" Scenes: the generated benchmark `{plan['scenes']}` (runs train on its training "
            "scenes; every protocol number, DLS's too, is on its held-out test scenes; the "
            "validation protocol on its training scenes)."
            if plan.get("scenes", "paper") != "paper"
            else ""
        )
        + f" Wall time of this invocation {results['wall_time_s']:.0f} s (runs finished "
        "earlier are reused).",
        "",
        "| result | paper | requirement | " + " | ".join(f"`{r}`, {m}" for r, m in cols) + " |",
        "|---|---|---|" + "---|" * len(cols),
    ]

    def row(label: str, paper: str, req: str, values: list[str]) -> None:
        lines.append(f"| {label} | {paper} | {req} | " + " | ".join(values) + " |")

    cells = [recipes[r]["modes"][m] for r, m in cols]

    def g10(cell: dict[str, Any]) -> str:
        gens = cell["primary"]["generations_to_10cm"]
        hit = [g for g in gens if g is not None]
        return f"{len(hit)}/{len(gens)} runs" + (f", median {int(np.median(hit))}" if hit else "")

    row(
        "primary: runs whose best-so-far reaches < 10 cm",
        "< 100 gen.",
        "< 100",
        [g10(c) for c in cells],
    )
    row(
        "primary: best-so-far mean test distance at generation 100",
        "< 10 cm",
        "< 10 cm",
        [_pm(c["primary"]["best_so_far_at_100_cm"], " cm") for c in cells],
    )
    row(
        "primary: % of test trials within 10 cm",
        "98%",
        "≥ 98%",
        [_pm(c["primary"]["pct_within_10cm"]) for c in cells],
    )
    row(
        "primary: % of test trials that collide",
        "2%",
        "≤ 2% (hand)",
        [_pm(c["primary"]["pct_collision"]) for c in cells],
    )
    row(
        "primary: mean final distance",
        "",
        "",
        [_pm(c["primary"]["mean_final_distance_cm"], " cm") for c in cells],
    )
    row(
        "secondary after primary: mean final distance where the primary ended within 10 cm",
        "≈ 1 cm",
        "≤ 1 cm",
        [
            _pm(c["secondary"]["mean_final_distance_cm_where_primary_within_10cm"], " cm", 2)
            for c in cells
        ],
    )
    row(
        "secondary after primary: % of all trials within 1 cm",
        "",
        "",
        [_pm(c["secondary"]["pct_within_1cm"]) for c in cells],
    )
    row(
        "secondary after primary: mean final distance, all trials",
        "",
        "",
        [_pm(c["secondary"]["mean_final_distance_cm"], " cm", 2) for c in cells],
    )
    row(
        "DLS baseline: % collisions",
        "11%",
        "11% ± 2% (hand)",
        [f"{results['dls'][m]['pct_collision']:.1f}%" for _, m in cols],
    )
    row(
        "primary: wall time per run",
        "",
        "≤ 10 min (default)",
        [_pm(c["primary"]["wall_time_s"], " s", 0) for c in cells],
    )
    row("primary: trials per run", "", "", [_pm(c["primary"]["trials_used"], "", 0) for c in cells])
    lines += ["", "## Where we miss the paper", ""]
    missed = []
    for r, m in cols:
        cell = recipes[r]["modes"][m]
        within = cell["primary"]["pct_within_10cm"]["mean"]
        if within < 98.0:
            missed.append(
                f"- `{r}`, {m}: primary networks end within 10 cm in {within:.1f}% of test "
                f"trials (paper 98%, {98.0 - within:.1f} points short) and collide in "
                f"{cell['primary']['pct_collision']['mean']:.1f}% (paper 2%). "
                "`docs/recipes.md` shows which experiments explain the gap."
            )
        final = cell["secondary"]["mean_final_distance_cm_where_primary_within_10cm"]["mean"]
        if math.isfinite(final) and final > 1.0:
            missed.append(
                f"- `{r}`, {m}: the secondary ends {final:.2f} cm from the target on average "
                "where the primary ended within 10 cm (paper ≈ 1 cm)."
            )
    lines += missed or ["- nothing: every requirement is met."]
    lines += ["", "## Networks to ship", ""]
    for r, m in cols:
        cell = recipes[r]["modes"][m]
        seed = cell["primary"]["selected_seed"]
        v = cell["primary"]["validation"][seed]
        lines.append(
            f"- `{r}`, {m}: run {seed} (primary and its secondary): "
            f"{v['pct_within_10cm']:.1f}% within 10 cm, {v['mean_final_distance_cm']:.1f} cm "
            f"mean on the validation protocol ({int(v['n_trials'])} trials on the first 100 "
            "training targets), the best of the runs; chosen without the test set."
        )
    lines += ["", "## Recipes, knob by knob", ""]
    for r, data in recipes.items():
        lines += [f"### `{r}`", "", "| knob | value | label | why |", "|---|---|---|---|"]
        for k in data["knobs"]:
            lines.append(
                f"| `{k['name']}` | `{json.dumps(k['value'])}` | {k['label']} | {k['why']} |"
            )
        lines.append("")
    figures = [
        f"`{name}_{r}.png`"
        for r in recipes
        for name in ("fig5_primary", "fig6_secondary", "fig7_within_10cm")
    ]
    lines += ["Figures: " + ", ".join([*figures, "`collisions.png`"]) + ".", ""]
    return "\n".join(lines)


__all__ = [
    "PAPER",
    "Plan",
    "report_markdown",
    "reproduce",
    "select_run",
    "write_figures",
]
