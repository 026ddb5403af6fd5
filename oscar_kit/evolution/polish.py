"""Polishing an evolved network's weights with CMA-ES (*beyond the paper*).

SANE finds a network's structure and rough weights; its last generations improve the best
network only slowly (``docs/recipes.md``: 600 → 2,000 generations gained 1.2 points). A
polish stage then adapts the champion's gene weights, its connections held fixed, by CMA-ES
(Hansen's ``cma`` package) on a low-noise fitness: every candidate of a CMA-ES generation is
scored on the same ``trials`` training trials (common random numbers), drawn afresh each
generation, with the run's own fitness rule (score or log distance, collision penalty or
voids). Every ``select_every`` generations the search's mean is scored on a fixed set of
selection trials on *training* targets; the network kept is the best of those (and of the
starting network), so the test set only reports.

CMA-ES draws from numpy's global random state, which ``cma`` seeds itself; :func:`polish`
gives it a seed derived from the run's seed and keeps that state in its checkpoints, so a
polish gives the same network bit for bit, resumed or not.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import FileFormatError, InvalidArgument
from oscar_kit.evolution.config import EvolutionConfig, with_legacy_defaults
from oscar_kit.evolution.trials import (
    Outcomes,
    TrialRunner,
    TrialSet,
    draw_with_share,
    moves_needed,
    sample_trials,
)
from oscar_kit.files import temporary_path
from oscar_kit.ik import ElbowArmIK
from oscar_kit.network import ControllerNetwork, decode_neurons
from oscar_kit.targets import paper_targets
from oscar_kit.task import OUTCOMES

FloatArray = npt.NDArray[np.float64]
#: Random streams of the polish: its training trials and its selection trials.
_STREAM_POLISH = 7
_STREAM_SELECT = 6
CHECKPOINT = "polish_checkpoint.pkl"
_FORMAT = "oscar_kit.PolishCheckpoint"
_COLLISION = OUTCOMES.index("collision")


@dataclass(frozen=True)
class SelectionScore:
    """A network on the selection trials: the share of trials that end within the stage's
    criterion without a collision (10 cm for a primary, the paper's Fig. 7; 1 cm for a
    secondary, its Fig. 6 goal), the collisions, and the mean final distance [cm]. Higher
    share first, then lower distance."""

    pct_within: float
    pct_collision: float
    mean_distance_cm: float

    def better_than(self, other: SelectionScore) -> bool:
        if self.pct_within != other.pct_within:
            return self.pct_within > other.pct_within
        return self.mean_distance_cm < other.mean_distance_cm


def selection_trials(config: EvolutionConfig, runner: TrialRunner) -> TrialSet:
    """The polish's fixed selection trials: ``config.polish_select_trials`` training targets,
    placements and starts drawn once per run from ``(seed, 6, i)``."""
    rngs = [
        np.random.default_rng([config.seed, _STREAM_SELECT, i])
        for i in range(config.polish_select_trials)
    ]
    return sample_trials(runner.robot, paper_targets().train, rngs, runner)


def polish_trials(
    config: EvolutionConfig, runner: TrialRunner, generation: int, ik: ElbowArmIK | None = None
) -> TrialSet:
    """The common training trials of polish generation ``generation``: candidate ``j`` is
    drawn from ``(seed, 7, generation, j)``. The first candidates are natural draws; with
    ``config.polish_far``, that share of the trials are the first candidates after them that
    need at least ``config.polish_far_moves`` full-step moves (:func:`moves_needed`, by
    ``ik``, made from the runner's robot if not given)."""

    def draw(lo: int, hi: int) -> TrialSet:
        rngs = [
            np.random.default_rng([config.seed, _STREAM_POLISH, generation, j])
            for j in range(lo, hi)
        ]
        return sample_trials(runner.robot, paper_targets().train, rngs, runner)

    if not config.polish_far:
        return draw(0, config.polish_trials)
    solver = ElbowArmIK(runner.robot) if ik is None else ik

    def far(pool: TrialSet) -> npt.NDArray[np.bool_]:
        return moves_needed(solver, pool) >= config.polish_far_moves

    what = f"needing {config.polish_far_moves} moves or more (polish_far)"
    return draw_with_share(draw, config.polish_trials, config.polish_far, far, what, 6)


#: The selection criterion [cm] per stage.
CRITERION_CM = {"primary": 10.0, "secondary": 1.0}


def _score(outcomes: Outcomes, stage: str) -> SelectionScore:
    collided = outcomes.outcome == _COLLISION
    within = (outcomes.final_distance_cm < CRITERION_CM[stage]) & ~collided
    return SelectionScore(
        100.0 * float(np.mean(within)),
        100.0 * float(np.mean(collided)),
        float(np.mean(outcomes.final_distance_cm)),
    )


class Polish:
    """The CMA-ES polish of one network (see the module docstring).

    Args:
        config: The run's settings (``polish_*`` fields, fitness rule, stage, seed).
        runner: The run's trial runner (its back-end runs the candidates).
        start: The network to polish (its labels stay, or, with ``polish_dense``, it is
            written with one gene per unit first; its weights are the start point).
        fitness: Per-network fitness of outcomes with ``n`` rows per network, as the run's
            (:meth:`~oscar_kit.evolution.run.EvolutionRun.fitness` for ``n`` trials).
        out_dir: Where the checkpoint is written (and read on resume).
    """

    #: What the checkpoint and messages call this stage, and its progress bar.
    name = "polish"
    description = "polish (CMA-ES)"
    #: The checkpoint's file name in the run folder.
    checkpoint = CHECKPOINT
    #: The random stream of CMA-ES's own seed.
    stream = _STREAM_POLISH
    #: Whether ``polish_dense`` applies (the reflex searches its own columns instead).
    takes_dense = True

    def __init__(
        self,
        config: EvolutionConfig,
        runner: TrialRunner,
        start: ControllerNetwork,
        fitness: Callable[[Outcomes, int], FloatArray],
        out_dir: Path,
    ) -> None:
        if self.generations_of(config) < 1:
            raise InvalidArgument(f"{self.name} needs {self.name}_generations >= 1")
        self.config = config
        self.runner = runner
        self.start = start.dense() if config.polish_dense and self.takes_dense else start
        self.fitness = fitness
        self.path = out_dir / self.checkpoint
        self._select = selection_trials(config, runner)
        self._ik = ElbowArmIK(runner.robot) if config.polish_far else None
        #: CMA-ES generations done by the last :meth:`run` call.
        self.done = 0

    # ------------------------------------------------------------------ what is searched
    @staticmethod
    def generations_of(config: EvolutionConfig) -> int:
        """The stage's number of CMA-ES generations in ``config``."""
        return config.polish_generations

    @property
    def settings(self) -> dict[str, Any]:
        """The stage's knobs (a checkpoint of other settings is refused)."""
        return self.config.polish_settings()

    @property
    def keep(self) -> str:
        """Which search mean the stage keeps: ``"best"`` (by the selection score) or
        ``"last"`` (the last generation's; the reflex's ``reflex_keep``)."""
        return "best"

    @property
    def sigma(self) -> float:
        """CMA-ES's initial step size."""
        return self.config.polish_sigma

    @property
    def popsize(self) -> int:
        """CMA-ES's candidates per generation."""
        return self.config.polish_popsize

    def start_point(self) -> FloatArray:
        """The search's start: the start network's gene weights, flat."""
        return self.start.weights.ravel().copy()

    def trials(self, generation: int) -> TrialSet:
        """The common training trials of a CMA-ES generation."""
        return polish_trials(self.config, self.runner, generation, self._ik)

    def network(self, point: FloatArray, metadata: dict[str, Any]) -> ControllerNetwork:
        """The network at a search point (here: the start network with other gene weights)."""
        s = self.start
        return ControllerNetwork(
            s.labels,
            np.asarray(point, dtype=np.float64).reshape(s.weights.shape),
            s.stage,
            metadata,
            s.input_scale,
            s.output_scale,
        )

    def _matrices(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The scaled weight matrices of search points (rows)."""
        s = self.start
        w = points.reshape((-1, *s.weights.shape))
        w_in, w_out = decode_neurons(np.broadcast_to(s.labels, w.shape), w, s.n_inputs)
        return w_in * s.input_scale, w_out * s.output_scale

    def select_score(self, point: FloatArray) -> SelectionScore:
        """A search point (for the polish: one network's genes, flat) on the selection
        trials."""
        w_in, w_out = self._matrices(point)
        out = self.runner.run_matrices(w_in[0], w_out[0], self._select, self.start.stage)
        return _score(out, self.start.stage)

    def _evaluate(self, candidates: FloatArray, generation: int) -> FloatArray:
        trials = self.trials(generation)
        n, p = len(trials), len(candidates)
        w_in, w_out = self._matrices(candidates)
        rows = np.repeat(np.arange(p), n)
        tiled = np.tile(np.arange(n), p)
        batch = TrialSet(trials.placement[tiled], trials.start_q[tiled], trials.target[tiled])
        out = self.runner.run_matrices(w_in[rows], w_out[rows], batch, self.start.stage)
        fit = self.fitness(out, n)
        if self.penalty:
            collided = (out.outcome == _COLLISION).reshape(-1, n)
            fit = fit - self.penalty * collided.mean(axis=1)
        return fit

    @property
    def penalty(self) -> float:
        """Subtracted from a candidate's fitness per collision, on top of ``fitness``
        (``polish_penalty``)."""
        return self.config.polish_penalty

    # ------------------------------------------------------------------ state
    def _save(self, state: dict[str, Any]) -> None:
        tmp = temporary_path(self.path, ".pkl")
        try:
            with tmp.open("wb") as fh:
                pickle.dump({"format": _FORMAT, **state}, fh)
            os.replace(tmp, self.path)
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()

    def continues(self, state: dict[str, Any]) -> bool:
        """Whether a checkpoint's search is this one's: the same settings, or the same but for
        the number of generations, saved at a selection point no later than this search's end
        (its selections so far are then this search's too, and CMA-ES's path is the same, so
        the result is that of this search from the start, bit for bit)."""
        mine = dict(self.settings)
        theirs = with_legacy_defaults(dict(state.get("settings") or {}), mine)
        if theirs == mine:
            return True
        key = f"{self.name}_generations"
        done = int(state.get("generation", -1))
        at_selection = done % self.config.polish_select_every == 0
        return (
            theirs.pop(key, None) is not None
            and done <= mine.pop(key)
            and at_selection
            and (theirs == mine)
        )

    def _load(self) -> dict[str, Any]:
        # The checkpoint is this run's own file (written by _save); it holds CMA-ES's state.
        try:
            with self.path.open("rb") as fh:
                state = pickle.load(fh)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError) as exc:
            raise FileFormatError(
                f"{self.name} checkpoint {str(self.path)!r} is damaged: {exc}"
            ) from exc
        if not isinstance(state, dict) or state.get("format") != _FORMAT:
            raise FileFormatError(f"{str(self.path)!r} is not an oscar_kit {self.name} checkpoint")
        if not self.continues(state):
            raise InvalidArgument(
                f"the {self.name} checkpoint in {str(self.path.parent)!r} has other "
                f"{self.name} settings ({state.get('settings')}); remove it or use another --out"
                " (a search continues into a longer one only from a checkpoint at a multiple "
                f"of polish_select_every={self.config.polish_select_every} generations)"
            )
        if not np.array_equal(state["start"], self.start_point()):
            raise InvalidArgument(
                f"the {self.name} checkpoint in {str(self.path.parent)!r} started from another "
                "network (the stage before it now ends elsewhere, e.g. after a longer polish); "
                f"remove {self.path.name} to run this stage again, or use another --out"
            )
        state["settings"] = self.settings
        return state

    def run(
        self,
        progress: bool = False,
        stop_after: int | None = None,
    ) -> tuple[FloatArray, list[dict[str, float]], int, bool]:
        """Search (continuing a checkpoint in the output folder if there is one).

        Returns the kept search point (for the polish: the gene weights, flat), the history
        (one row per selection point), the generation it comes from (0: the start network was
        kept) and whether the search is finished (``False`` when ``stop_after`` generations of
        this call ended it early, as a killed run in tests).
        """
        import cma

        cfg = self.config
        generations = self.generations_of(cfg)
        if self.path.is_file():
            state = self._load()
            np.random.set_state(state["numpy_state"])  # noqa: NPY002 (cma draws from it)
        else:
            x0 = self.start_point()
            seed = int(np.random.default_rng([cfg.seed, self.stream]).integers(1, 2**31 - 1))
            es = cma.CMAEvolutionStrategy(
                x0, self.sigma, {"seed": seed, "popsize": self.popsize, "verbose": -9}
            )
            first = self.select_score(x0)
            state = {
                "settings": self.settings,
                "start": x0,
                "es": es,
                "generation": 0,
                "best": x0.copy(),
                "best_generation": 0,
                "best_score": first,
                "history": [_row(0, first, first, float(self.sigma), 0.0)],
                "elapsed_s": 0.0,
            }
        es = state["es"]
        bar = None
        if progress:
            import sys

            from tqdm import tqdm

            bar = tqdm(
                total=generations,
                initial=state["generation"],
                desc=self.description,
                unit="gen",
                file=sys.stderr,
            )
        started = time.perf_counter() - state["elapsed_s"]
        done = self.done = 0
        try:
            while state["generation"] < generations:
                g = state["generation"]
                candidates = np.asarray(es.ask(), dtype=np.float64)
                fit = self._evaluate(candidates, g)
                fit = np.where(np.isfinite(fit), fit, -np.inf)
                es.tell(list(candidates), list(-fit))
                state["generation"] = g + 1
                done = self.done = done + 1
                if state["generation"] % cfg.polish_select_every == 0 or (
                    state["generation"] == generations
                ):
                    mean = np.asarray(es.mean, dtype=np.float64)
                    score = self.select_score(mean)
                    if score.better_than(state["best_score"]):
                        state["best"], state["best_score"] = mean.copy(), score
                        state["best_generation"] = state["generation"]
                    state["history"].append(
                        _row(
                            state["generation"],
                            score,
                            state["best_score"],
                            float(es.sigma),
                            time.perf_counter() - started,
                        )
                    )
                    state["elapsed_s"] = time.perf_counter() - started
                    state["numpy_state"] = np.random.get_state()  # noqa: NPY002
                    self._save(state)
                    if bar is not None:
                        bar.set_postfix(
                            best=f"{state['best_score'].pct_within:.1f}%", refresh=False
                        )
                if bar is not None:
                    bar.update(1)
                if stop_after is not None and done >= stop_after:
                    break
        finally:
            if bar is not None:
                bar.close()
        finished = state["generation"] >= generations
        if finished and self.keep == "last":
            last = np.asarray(es.mean, dtype=np.float64).copy()
            return last, list(state["history"]), int(state["generation"]), finished
        return state["best"], list(state["history"]), int(state["best_generation"]), finished


def _row(
    generation: int, score: SelectionScore, best: SelectionScore, sigma: float, wall: float
) -> dict[str, float]:
    return {
        "polish_generation": generation,
        "select_pct_within": score.pct_within,
        "select_pct_collision": score.pct_collision,
        "select_mean_distance_cm": score.mean_distance_cm,
        "best_select_pct_within": best.pct_within,
        "best_select_mean_distance_cm": best.mean_distance_cm,
        "sigma": sigma,
        "wall_time_s": wall,
    }
