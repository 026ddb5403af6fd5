"""Named evolution recipes: the paper's, and the toolkit's default, knob by knob.

A recipe is a set of :class:`~oscar_kit.evolution.EvolutionConfig` settings with, for each knob,
whether the paper fixes it (``"paper"``), leaves it open so that we decided it by measurement
(``"within the paper"``), or departs from what the paper says (``"beyond the paper"``), and the
measurement that chose it (``docs/recipes.md`` has the ablation table).

* ``paper``: everything the paper fixes, as it says (one noisy trial per network, the score as
  fitness, 200 generations, SANE's sizes and rates, each generation's champion tested on the 50
  test targets and the best by that test kept); what it leaves open decided by our data.
* ``default``: the best recipe we found; every departure from ``paper`` is listed with its
  measured effect.

``recipe_config("default", seed=3, mode="full_arm")`` gives the settings of one run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from oscar_kit.errors import check_choice
from oscar_kit.evolution import EvolutionConfig

Label = Literal["paper", "within the paper", "beyond the paper"]


@dataclass(frozen=True)
class Knob:
    """One setting of a recipe.

    Attributes:
        name: The :class:`~oscar_kit.evolution.EvolutionConfig` field (``params.x`` for a SANE
            parameter).
        value: Its value in the recipe.
        label: ``"paper"``, ``"within the paper"`` or ``"beyond the paper"``.
        why: What the paper says, or the measurement that chose the value.
    """

    name: str
    value: Any
    label: Label
    why: str


@dataclass(frozen=True)
class Recipe:
    """A named set of knobs (see the module docstring)."""

    name: str
    summary: str
    knobs: tuple[Knob, ...]
    #: Per stage (``"secondary"``), collision mode (``"full_arm"``) or both
    #: (``"full_arm/primary"``), knobs that replace the recipe's there (e.g. fewer secondary
    #: generations), applied in this order.
    stage_knobs: tuple[tuple[str, tuple[Knob, ...]], ...] = ()

    def settings(self, stage: str = "primary", mode: str = "hand") -> dict[str, Any]:
        """The knobs of ``stage`` in ``mode`` as :class:`EvolutionConfig` overrides
        (``params`` nested)."""
        knobs = dict((k.name, k) for k in self.knobs)
        for name, extra in self.stage_knobs:
            if name in (stage, mode, f"{mode}/{stage}"):
                knobs.update((k.name, k) for k in extra)
        out: dict[str, Any] = {}
        for knob in knobs.values():
            if knob.name.startswith("params."):
                out.setdefault("params", {})[knob.name.removeprefix("params.")] = knob.value
            else:
                out[knob.name] = knob.value
        return out

    def config(self, **overrides: Any) -> EvolutionConfig:
        """The settings of one run of this recipe (``seed``, ``mode``, ``stage``, ... given as
        overrides; a ``params`` override merges key by key). Other ``sensors`` than the
        recipe's are read by the reflex too, unless ``reflex_sensors`` is given as well."""
        from oscar_kit.sweep import config_from_dict, merge_settings

        stage = str(overrides.get("stage", "primary"))
        mode = str(overrides.get("mode", "hand"))
        settings = self.settings(stage, mode)
        if "sensors" in overrides and "reflex_sensors" not in overrides:
            settings["reflex_sensors"] = None
        return config_from_dict(merge_settings(settings, overrides))


_PAPER_KNOBS = (
    Knob(
        "generations",
        200,
        "paper",
        "200 generations per stage (§5.1).",
    ),
    Knob(
        "trials_per_network",
        1,
        "paper",
        "each network is evaluated over a single randomly selected target (§5.1).",
    ),
    Knob("common_trials", False, "paper", "each evaluation draws its own target (§5.1)."),
    Knob("fitness", "score", "paper", "the fraction of the start distance covered (§5.1)."),
    Knob("collision_penalty", 0.0, "paper", "the score alone (§5.1)."),
    Knob(
        "select_on",
        "test",
        "paper",
        "the best network of each generation is tested on the 50-target test set and the "
        "overall best kept (§5.1); the reported protocol uses the same test targets.",
    ),
    Knob(
        "params.neuron_mutation",
        "below_top",
        "paper",
        "SANE mutates every neuron ranked below the breeders in place.",
    ),
    Knob(
        "joint_limits",
        "saturate",
        "within the paper",
        "the paper names only the floor as illegal and its networks cannot sense the joint "
        "angles; joints stop at their limits (docs/evolution_findings.md: +12 points for SANE, "
        "10 runs each).",
    ),
    Knob(
        "input_scale",
        0.1,
        "within the paper",
        "the paper fixes the inputs (cm, capped at 10), not the weight scale; with the "
        "output scale 0.1, inputs x 0.1 did best on the validation protocol (docs/recipes.md).",
    ),
    Knob(
        "output_scale",
        0.1,
        "within the paper",
        "the gain of the magnitude sigmoids, which the paper leaves open: at 1 the steps are "
        "all-or-nothing (full 5 degrees beside the target); 0.1 lifts the paper's budget from "
        "29% to 49% within 10 cm, 5 seeds each (docs/recipes.md).",
    ),
)


def _replace(knobs: tuple[Knob, ...], *changes: Knob) -> tuple[Knob, ...]:
    """``knobs`` with the knobs of the same name replaced (new ones appended)."""
    by_name = {k.name: k for k in changes}
    out = tuple(by_name.pop(k.name, k) for k in knobs)
    return out + tuple(by_name.values())


SECONDARY_POLISH = Knob(
    "polish_generations",
    1200,
    "beyond the paper",
    "1,200 CMA-ES generations after the secondary's SANE, kept by the share of selection "
    "trials within 1 cm: over the 10 reproduction runs, paired, the mean final distance where "
    "the primary ended within 10 cm fell from 1.23 cm (300 generations) to 0.85 cm on the "
    "validation protocol, every run gaining; about 6 minutes a run (docs/recipes.md).",
)

_DEFAULT_KNOBS = _replace(
    _PAPER_KNOBS,
    Knob(
        "common_trials",
        True,
        "beyond the paper",
        "every network of a generation is scored on the same trials (common random "
        "numbers), so selection compares networks, not their luck in the draw.",
    ),
    Knob(
        "trials_per_network",
        10,
        "beyond the paper",
        "ten common trials per network and generation.",
    ),
    Knob(
        "fitness",
        "log_distance",
        "beyond the paper",
        "log((d_start + 1 cm) / (d_final + 1 cm)): the score barely separates ending 10 cm "
        "from 2 cm away, and the evolved networks step at the full 5 degrees beside the target.",
    ),
    Knob(
        "input_scale",
        1.0,
        "within the paper",
        "raw cm: with the other knobs of this recipe, inputs x 0.1 did worse on the "
        "validation protocol (65.7% vs 68.5%, 5 seeds each).",
    ),
    Knob(
        "params.neuron_mutation",
        "offspring",
        "beyond the paper",
        "only the children mutate: with the paper's rule the networks of the kept top 20% "
        "of blueprints are intact in the next generation only 26% of the time (80% here).",
    ),
    Knob(
        "generations",
        600,
        "beyond the paper",
        "600 primary generations (paper: 200): 72.4% vs 68.5% within 10 cm on the validation "
        "protocol, 5 seeds each; about 2 minutes a run.",
    ),
    Knob(
        "select_on",
        "validation",
        "beyond the paper",
        "the overall best network is chosen on 50 trials of training targets, so the test set "
        "only reports.",
    ),
    Knob(
        "polish_generations",
        600,
        "beyond the paper",
        "after SANE, 600 CMA-ES generations on the champion's gene weights (connections "
        "fixed; 32 candidates x 200 common trials each): 78.7 +- 1.3% within 10 cm on the "
        "validation protocol against 67.7 +- 5.2% for the same runs' SANE champions, 5 seeds; "
        "about 4 minutes a run.",
    ),
    Knob(
        "full_step_at",
        0.8,
        "beyond the paper",
        "a joint moves by min(1, magnitude / 0.8) of the 5-degree step limit (the paper: the "
        "magnitude times the limit, a sigmoid that never reaches the full step, so the "
        "networks never took it on the long turns): over 10 runs paired with the paper's "
        "decoding, +1.7 +- 2.2 points within 10 cm on the validation protocol (85.2 +- 2.0% "
        "vs 83.5 +- 1.8%; 7 of 10 runs gaining), collisions +0.1 +- 1.0 points, in hand mode "
        "(docs/recipes.md); in full-arm mode, over 10 runs from scratch paired likewise, "
        "+2.6 +- 4.5 points (74.1 +- 2.9% vs 71.5 +- 3.0%; 8 of 10 gaining), collisions "
        "-0.3 +- 1.0 (docs/sensor_layouts.md).",
    ),
)


_REFLEX_KNOBS = (
    Knob(
        "reflex_generations",
        1000,
        "beyond the paper",
        "after the polish, 1,000 CMA-ES generations on the primary's sensor-to-hidden weights "
        "alone, its behaviour in free space held fixed (oscar_kit.evolution.reflex): SANE and "
        "the polish learn to reach, not to avoid (their networks collide as often as DLS). "
        "At 300 generations, on the 10-run reproduction's primaries 0-4, collisions on the "
        "validation protocol fell from 13.0% to 8.3 +- 2.9% and reaching rose from 78.9% to "
        "82.0%; the selection curves were still falling. With 1,000, over the 10 reproduction "
        "runs (paired), collisions fell from 11.6% to 5.4% and reaching rose from 78.6% to "
        "81.9% on the test protocol, every run gaining (docs/recipes.md).",
    ),
    Knob(
        "reflex_sensors",
        "paper_camera",
        "within the paper",
        "the reflex turns the six hand sensors to the hand's frame: the paper names them "
        "'in back of, in front of, to the left of, to the right of, above, and below the end "
        "effector' and leaves their frame open; the design puts them on world axes, where the "
        "same reflex left collisions at 11.7 +- 0.7% (5 seeds, docs/recipes.md). Seeing 20 cm "
        "instead of 10 (camera_20cm) was measured over 10 runs and not adopted: the primary "
        "traded 0.9 points of reaching for 0.9 fewer collisions, and the secondary, which reads "
        "the primary's layout, ended 1.63 cm from the target instead of 0.74.",
    ),
    Knob(
        "reflex_keep",
        "best",
        "beyond the paper",
        "the reflex keeps the CMA-ES mean with the most selection trials within 10 cm without "
        "a collision; in hand mode keeping its last mean instead made no difference "
        "(+0.1 +- 0.8 points within 10 cm, -0.0 +- 0.4 collisions on validation, 5 runs; "
        "docs/sensor_layouts.md): the hand reflex levels off within its 1,000 generations.",
    ),
    Knob(
        "reflex_blocked",
        0.5,
        "beyond the paper",
        "half of the reflex's training trials have the box in the straight path of the hand "
        "(one in eight does in the natural draw), so that avoiding pays; 0.75 measured the "
        "same (5 runs, docs/recipes.md item 8).",
    ),
    Knob(
        "reflex_penalty",
        1.0,
        "beyond the paper",
        "a collided reflex trial loses 1 from its log-distance fitness; 2 measured the same "
        "(5 runs, docs/recipes.md item 8).",
    ),
)

RECIPES: dict[str, Recipe] = {
    "paper": Recipe(
        "paper",
        "Everything the paper fixes, as it says; open points decided by our data.",
        _PAPER_KNOBS,
    ),
    "default": Recipe(
        "default",
        "The toolkit's recipe: the best found; each departure from the paper is measured in "
        "docs/recipes.md.",
        _DEFAULT_KNOBS + _REFLEX_KNOBS,
        (
            (
                "secondary",
                (
                    Knob(
                        "generations",
                        200,
                        "paper",
                        "the secondary stage keeps the paper's 200 generations (the paper's "
                        "secondaries reached 1 cm within 80).",
                    ),
                    SECONDARY_POLISH,
                    Knob(
                        "sensors",
                        "paper_camera",
                        "within the paper",
                        "the secondary reads the six hand sensors in the frame the primary's "
                        "reflex turned them to, at 10 cm. Behind a full-arm primary whose "
                        "reflex grew the arm layout's rings in at 20 cm, it runs under that "
                        "layout read at 10 cm (the primary's readings capped) and reads only "
                        "the six, the rings unconnected: over the full-arm reproduction's 10 "
                        "runs it ends 0.92 +- 0.50 cm from the target where the primary ended "
                        "within 10 cm (57.8% of all trials within 1 cm); behind the 10 cm "
                        "primaries before, 0.76 +- 0.40 cm (62.4%, 3 runs), and evolved to "
                        "read the rings as well, 1.69 +- 0.56 cm (34.2%) "
                        "(docs/sensor_layouts.md).",
                    ),
                    Knob("reflex_generations", 0, "paper", "the reflex is a primary stage."),
                    Knob(
                        "full_step_at",
                        1.0,
                        "paper",
                        "the secondary decodes its 1-degree steps as the paper does (0.8 was "
                        "measured on the primary only).",
                    ),
                ),
            ),
            (
                "full_arm",
                (
                    Knob(
                        "polish_generations",
                        600,
                        "beyond the paper",
                        "600 CMA-ES generations of the secondary in full-arm mode (1,200 in "
                        "hand mode; a full-arm generation costs about 5x a hand-mode one, and "
                        "a secondary's trials run the primary first): over the 3 runs of the "
                        "full-arm reproduction, paired, 300 generations brought the mean final "
                        "distance where the primary ended within 10 cm from 1.85 to 1.23 cm on "
                        "the validation protocol (within 1 cm: 28.6% -> 53.4%), and 600 "
                        "instead of 300 (behind the 600-generation reflex's primaries) from "
                        "1.07 to 1.00 cm (58.2% -> 61.0%), every run gaining at both steps; "
                        "a secondary run takes about 15 min with two side by side "
                        "(docs/sensor_layouts.md).",
                    ),
                ),
            ),
            (
                "full_arm/primary",
                (
                    Knob(
                        "polish_generations",
                        300,
                        "beyond the paper",
                        "300 CMA-ES generations after SANE in full-arm mode (600 in hand mode; "
                        "a full-arm generation costs about 5x a hand-mode one): over 5 runs "
                        "of this recipe, paired, 63.6% -> 67.1% within 10 cm on the "
                        "validation protocol, every run gaining (docs/sensor_layouts.md).",
                    ),
                    Knob(
                        "reflex_sensors",
                        "arm_camera_20cm",
                        "beyond the paper",
                        "in full-arm mode the reflex grows the arm layout's forearm rings into "
                        "the network beside the hand's six sensors, turned to the hand frame "
                        "(the paper's section 6 puts sensors along the arm as its next step), "
                        "and reads them all at 20 cm instead of the paper's 10. At 10 cm "
                        "(arm_camera), with the two knobs below, over 10 runs paired with the "
                        "paper_camera reflex, collisions on the validation protocol fell by "
                        "3.0 +- 0.6 points (17.6% -> 14.6%; test 17.0% -> 14.1%), reaching "
                        "unchanged; at 20 cm, keeping the last mean, over the same 10 runs "
                        "paired with that 10 cm reflex, by 5.9 +- 0.9 more (14.6% -> 8.7%; "
                        "test 14.1% -> 8.3%), every run gaining, for 2.1 +- 0.4 points of "
                        "reaching (74.6% -> 72.5%; test 72.4% -> 69.6%). Five collisions in "
                        "six were unseen one move before the hit at 10 cm "
                        "(docs/sensor_layouts.md).",
                    ),
                    Knob(
                        "reflex_keep",
                        "last",
                        "beyond the paper",
                        "the full-arm reflex keeps its last generation's mean: at 20 cm the "
                        "selection score (trials within 10 cm without a collision) peaks "
                        "early in some runs, and the mean it keeps collides more (run 1: "
                        "generation 200, 13.4% on validation; its last mean 8.1%). Over 5 runs "
                        "paired, at 20 cm, collisions on validation 10.3% -> 8.6%, reaching "
                        "+0.3 points; at 10 cm, over 10 runs, -0.6 +- 0.8 collision points "
                        "(docs/sensor_layouts.md).",
                    ),
                    Knob(
                        "reflex_blocked_rule",
                        "start_collides",
                        "beyond the paper",
                        "the reflex's blocked trials are those where the network before it "
                        "collides with any link, not only those with the box in the hand's "
                        "path: the rings can only learn on trials where the forearm hits. "
                        "Either change alone, at 300 generations, measured nothing; this one "
                        "alone at 1,200 generations (the six hand sensors) measured nothing "
                        "either, over 5 paired runs: the rings carry the gain "
                        "(docs/sensor_layouts.md).",
                    ),
                    Knob(
                        "reflex_generations",
                        1200,
                        "beyond the paper",
                        "1,200 reflex generations after the polish in full-arm mode (1,000 in "
                        "hand mode): with the paper's six sensors turned to the hand frame, "
                        "over 5 runs, paired, 300 generations took collisions on the "
                        "validation protocol from 22.8% to 19.9% and 600 to 17.8%, reaching "
                        "rising; 1,200 gained nothing more with them (3 runs). With the arm "
                        "layout (reflex_sensors; 224 sensor weights instead of 96) 600 were mixed "
                        "(-1.2 +- 1.9 points of collisions over 5 runs) and 1,200 lowered "
                        "them in every run; about 13 min more a run than 600 "
                        "(docs/sensor_layouts.md).",
                    ),
                ),
            ),
        ),
    ),
}


def get_recipe(name: str) -> Recipe:
    """The recipe called ``name`` (one of :data:`RECIPES`)."""
    check_choice("recipe", name, tuple(RECIPES))
    return RECIPES[name]


def recipe_config(name: str, **overrides: Any) -> EvolutionConfig:
    """The settings of one run of recipe ``name`` (see :meth:`Recipe.config`)."""
    return get_recipe(name).config(**overrides)


def knob_table(recipes: Mapping[str, Recipe] | None = None) -> list[dict[str, Any]]:
    """One row per knob: its name, label, and value in each recipe."""
    recipes = RECIPES if recipes is None else recipes
    names: list[str] = []
    for recipe in recipes.values():
        names += [k.name for k in recipe.knobs if k.name not in names]
    rows = []
    for name in names:
        row: dict[str, Any] = {"knob": name}
        for recipe in recipes.values():
            knob = next((k for k in recipe.knobs if k.name == name), None)
            row[recipe.name] = None if knob is None else knob.value
            if knob is not None and knob.label != "paper":
                row["label"] = knob.label
        row.setdefault("label", "paper")
        rows.append(row)
    return rows


__all__ = ["RECIPES", "Knob", "Label", "Recipe", "get_recipe", "knob_table", "recipe_config"]
