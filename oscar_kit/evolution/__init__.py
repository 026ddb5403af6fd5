"""Evolution runs: the paper's primary and secondary stages with histories and checkpoints.

A run evolves one stage with :class:`~oscar_kit.sane.HierarchicalSANE` (design §6):

* every generation each blueprint's network is evaluated once, on a training target, a paper
  placement and a start drawn from ``default_rng([seed, generation, 2, index])`` (the paper's
  noisy single-trial fitness = the score);
* the generation's best network is tested on the 50 test targets, each with a placement and a
  start drawn once per run from ``default_rng([seed, 3, i])``; the overall best by that test
  (lowest mean final distance) is kept;
* at the end the overall best is evaluated on the full design §5 protocol.

Secondary stage: each trial first runs the fixed primary network (5° steps) until it stops, then
the secondary (1° steps) from there; the secondary's fitness is its score measured from where
it started, and its test distances are those of the combined controller.

Every random draw derives from ``(seed, generation, stream, index)``, so a run killed and
resumed from a checkpoint (``resume=True``) produces exactly the history of an uninterrupted
run; checkpoints are written atomically (a temporary file renamed over the old one). The
history's ``wall_time_s`` column is the only one that differs between two runs of one seed.

The package's modules: :mod:`~oscar_kit.evolution.config` (the settings),
:mod:`~oscar_kit.evolution.trials` (drawing and running the trials) and
:mod:`~oscar_kit.evolution.run` (the run loop, history and checkpoints).
"""

from oscar_kit.evolution.config import (
    FITNESS_RULES,
    LOG_DISTANCE_EPS_CM,
    SELECT_ON,
    STAGES,
    EvolutionConfig,
    FitnessRule,
    SelectOn,
)
from oscar_kit.evolution.run import (
    CHECKPOINT,
    HISTORY_COLUMNS,
    RUN_FILES,
    EvolutionRun,
    RunResult,
    generations_to,
    git_revision,
    make_run_backend,
    package_versions,
    replace_network,
)
from oscar_kit.evolution.trials import (
    Outcomes,
    TrialRunner,
    TrialSet,
    box_in_the_way,
    boxes_in_the_way,
    sample_trials,
    test_trials,
    training_trials,
    validation_trials,
)

__all__ = [
    "CHECKPOINT",
    "FITNESS_RULES",
    "HISTORY_COLUMNS",
    "LOG_DISTANCE_EPS_CM",
    "RUN_FILES",
    "SELECT_ON",
    "STAGES",
    "EvolutionConfig",
    "EvolutionRun",
    "FitnessRule",
    "Outcomes",
    "RunResult",
    "SelectOn",
    "TrialRunner",
    "TrialSet",
    "box_in_the_way",
    "boxes_in_the_way",
    "generations_to",
    "git_revision",
    "make_run_backend",
    "package_versions",
    "replace_network",
    "sample_trials",
    "test_trials",
    "training_trials",
    "validation_trials",
]
