"""Named recipes: settings, labels, and the CLI's use of them."""

from __future__ import annotations

import pytest

from oscar_kit.collision import MODES
from oscar_kit.errors import OscarError
from oscar_kit.evolution import EvolutionConfig
from oscar_kit.evolution.config import STAGES
from oscar_kit.recipes import RECIPES, get_recipe, knob_table, recipe_config
from oscar_kit.world.layout import get_layout


def test_paper_recipe_is_the_papers_settings() -> None:
    paper = recipe_config("paper", seed=4)
    # Everything the paper fixes is EvolutionConfig's default; the open points (joint-limit
    # rule, weight scales) are decided by measurement.
    assert paper == EvolutionConfig(
        seed=4, joint_limits="saturate", input_scale=0.1, output_scale=0.1
    )
    assert paper.trials_per_network == 1 and not paper.common_trials
    assert paper.fitness == "score" and paper.select_on == "test"
    assert paper.params.neuron_mutation == "below_top" and paper.generations == 200


def test_default_recipe_and_overrides() -> None:
    default = recipe_config("default", seed=1, mode="full_arm", params={"n_neurons": 400})
    settings = get_recipe("default").settings()
    assert default.mode == "full_arm" and default.seed == 1
    assert default.params.n_neurons == 400  # merged key by key with the recipe's params
    assert default.params.neuron_mutation == settings["params"]["neuron_mutation"]
    assert default.select_on == "validation"  # the test set only reports
    secondary = recipe_config("default", stage="secondary", primary_path="p.npz")
    assert secondary.generations == 200 and default.generations == 600
    # The polish: 600 generations in hand mode, 300 in full-arm mode (5x the cost per
    # generation); the secondary's 1,200 in hand mode, 600 in full-arm mode; none in the
    # paper's recipe.
    assert recipe_config("default").polish_generations == 600
    assert default.polish_generations == 300
    full_arm_secondary = recipe_config(
        "default", stage="secondary", mode="full_arm", primary_path="p.npz"
    )
    assert full_arm_secondary.polish_generations == 600
    assert secondary.polish_generations == 1200
    assert full_arm_secondary.reflex_generations == 0
    assert full_arm_secondary.generations == 200
    assert recipe_config("paper").polish_generations == 0
    assert recipe_config("paper", mode="full_arm").polish_generations == 0
    # Hand mode: the reflex turns the primary's sensors to the hand frame, and the secondary
    # reads them there; other sensors asked for are the reflex's too.
    hand = recipe_config("default")
    assert hand.reflex_generations == 1000 and hand.reflex_sensors == "paper_camera"
    assert recipe_config("default", stage="secondary", primary_path="p.npz").sensors == (
        "paper_camera"
    )
    # Full-arm mode: the reflex grows the arm layout's rings in beside the turned six, all read
    # at 20 cm, trained on the trials where the links collide, for longer, keeping its last
    # mean; the secondary reads the turned six at 10 cm (run under its primary's layout,
    # whose first sensors they are, nearer).
    assert default.reflex_generations == 1200 and default.sensors == "paper"
    assert default.reflex_sensors == "arm_camera_20cm" and default.reflex_keep == "last"
    assert hand.reflex_sensors == "paper_camera" and hand.reflex_keep == "best"
    assert default.reflex_blocked_rule == "start_collides"
    assert hand.reflex_blocked_rule == "hand_path"
    assert full_arm_secondary.sensors == "paper_camera"
    assert get_layout("arm_camera").shortens(get_layout("arm_camera_20cm"))
    arm = recipe_config("default", sensors="arm")
    assert arm.sensors == "arm" and arm.reflex_sensors is None and arm.reflex_generations
    # The full step at a magnitude of 0.8: the primaries of both modes (measured in each); the
    # secondaries keep the paper's decoding, as does the paper's recipe.
    assert hand.full_step_at == 0.8 and default.full_step_at == 0.8
    assert secondary.full_step_at == 1.0 and full_arm_secondary.full_step_at == 1.0
    assert recipe_config("paper").full_step_at == 1.0
    assert recipe_config("paper", mode="full_arm").full_step_at == 1.0


def test_every_knob_is_labelled_and_explained() -> None:
    for recipe in RECIPES.values():
        names = [k.name for k in recipe.knobs]
        assert len(names) == len(set(names))
        for knob in recipe.knobs:
            assert knob.label in ("paper", "within the paper", "beyond the paper")
            assert len(knob.why) > 20
    paper = {k.name: k for k in get_recipe("paper").knobs}
    for knob in get_recipe("default").knobs:
        # A default knob that differs from the paper's value is never labelled "paper".
        if knob.name in paper and knob.value != paper[knob.name].value:
            assert knob.label != "paper", knob.name
    # A stage-knob key names a stage, a mode, or both ("full_arm/primary"); a misspelt key
    # would never apply.
    places = {*STAGES, *MODES, *(f"{m}/{s}" for m in MODES for s in STAGES)}
    for recipe in RECIPES.values():
        for where, knobs in recipe.stage_knobs:
            assert where in places, where
            for knob in knobs:
                assert knob.label in ("paper", "within the paper", "beyond the paper")
                assert len(knob.why) > 20
    rows = knob_table()
    assert {r["knob"] for r in rows} >= {"fitness", "common_trials", "joint_limits"}


def test_unknown_recipe() -> None:
    with pytest.raises(OscarError, match="valid recipes are"):
        get_recipe("fast")
