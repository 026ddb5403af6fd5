"""One evolution run (:class:`EvolutionRun`): the generation loop on
:meth:`~oscar_kit.sane.HierarchicalSANE.run`, the history, atomic checkpoints and exact resume."""

from __future__ import annotations

import contextlib
import csv
import functools
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import (
    FileFormatError,
    InvalidArgument,
    OscarError,
    RunExists,
    WorkerLost,
)
from oscar_kit.evaluation import Report
from oscar_kit.evolution.config import EvolutionConfig
from oscar_kit.evolution.polish import Polish
from oscar_kit.evolution.reflex import Reflex
from oscar_kit.evolution.trials import (
    Outcomes,
    TrialRunner,
    TrialSet,
    concat_outcomes,
    draw_and_run,
    run_on_worker,
    run_scenes,
    test_trials,
    training_trials,
    trial_rules,
    validation_trials,
)
from oscar_kit.files import (
    FolderLock,
    atomic_write_text,
    check_output_dir,
    read_npz,
    read_npz_meta,
    temporary_path,
)
from oscar_kit.network import ControllerNetwork, decode_neurons, network_digest, widen_labels
from oscar_kit.reach.rules import same_sensors
from oscar_kit.robot import Oscar6
from oscar_kit.rollout import BatchedBackend, RolloutBackend
from oscar_kit.rollout.parallel import ProcessBackend, RayBackend, SplitBackend
from oscar_kit.sane import Generation, GenomeBatch, HierarchicalSANE, SANEState
from oscar_kit.task import (
    OUTCOMES,
)

FloatArray = npt.NDArray[np.float64]
CHECKPOINT = "checkpoint.npz"
POLISH_HISTORY = "polish_history.csv"
REFLEX_HISTORY = "reflex_history.csv"
HISTORY_COLUMNS = (
    "generation",
    "best_train_score",
    "mean_train_score",
    "test_mean_distance_cm",
    "test_pct_within_10cm",
    "test_pct_collision",
    "best_so_far_mean_distance_cm",
    "best_so_far_pct_within_10cm",
    "best_so_far_pct_collision",
    "evaluations",
    "moves",
    "wall_time_s",
)
_FORMAT_VERSION = 1


class _Pending(NamedTuple):
    """A generation bred and waiting for its champion's test to be recorded."""

    generation: int
    info: Generation
    train: Outcomes
    net: ControllerNetwork
    tests: Callable[[], tuple[Outcomes, Outcomes | None]]
    new_state: SANEState


@dataclass(frozen=True)
class RunResult:
    """What a finished run produced."""

    out_dir: Path
    history: list[dict[str, float]]
    best: ControllerNetwork
    best_generation: int
    final_report: Report | None
    state: SANEState


def git_revision() -> str:
    """The source tree's git commit, or ``"unknown"``."""
    try:
        root = Path(__file__).resolve().parent.parent
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


#: The installed distributions whose versions can change a run's numbers (the CMA-ES search and
#: the linear algebra behind it, the kinematics, the collisions, the compiled loops).
PROVENANCE_PACKAGES = ("numpy", "cma", "pin", "python-fcl", "numba", "trimesh")


def package_versions() -> dict[str, str]:
    """The Python version and those of :data:`PROVENANCE_PACKAGES` (``"not installed"`` for a
    missing one): a run made with other versions may not be the same bit for bit. Looked up
    once per process (about 2 ms; a run records it with every new best network)."""
    return dict(_package_versions())


@functools.cache
def _package_versions() -> dict[str, str]:
    from importlib import metadata
    from platform import python_version

    out = {"python": python_version()}
    for name in PROVENANCE_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


class _Progress(NamedTuple):
    """A run's state after its last finished generation: what a checkpoint holds."""

    state: SANEState
    history: list[dict[str, float]]
    best: ControllerNetwork | None
    best_generation: int
    best_metrics: dict[str, float]


def _atomic_write_text(path: Path, text: str) -> None:
    atomic_write_text(path, text)


#: The commands that started and resumed a run, in order, with the source tree's revision at
#: each (a run's networks record them as their provenance).
COMMANDS = "commands.json"
#: The files of a run in its folder (``overwrite`` removes exactly these).
RUN_FILES = (
    CHECKPOINT,
    COMMANDS,
    "config.json",
    "history.csv",
    "history.json",
    "best.npz",
    "final_report.json",
    "validation.json",
    "sane_best.npz",
    POLISH_HISTORY,
    "polish_checkpoint.pkl",
    "polished.npz",
    REFLEX_HISTORY,
    "reflex_checkpoint.pkl",
)


class EvolutionRun:
    """One evolution run writing into ``out_dir``.

    Args:
        config: The run's settings.
        out_dir: Output folder (created); holds ``checkpoint.npz``, ``history.csv``,
            ``history.json``, ``best.npz``, ``config.json`` and ``final_report.json``.
        robot: The arm (the default OSCAR-6 if omitted).
        progress: Show a progress bar on stderr.
        command: The command line recorded as provenance in the saved network.
    """

    def __init__(
        self,
        config: EvolutionConfig,
        out_dir: str | Path,
        *,
        robot: Oscar6 | None = None,
        progress: bool = True,
        command: str | None = None,
    ) -> None:
        self.config = config
        self.out_dir = Path(out_dir)
        self.robot = Oscar6() if robot is None else robot
        self.progress = progress
        self.command = " ".join(sys.argv) if command is None else command
        #: This run's commands so far (:data:`COMMANDS`): this one, until a resume reads the
        #: ones before it.
        self._commands: list[dict[str, str]] = [{"command": self.command, "git": git_revision()}]
        self._first_recorded = True
        self.sane = HierarchicalSANE(config.params)
        self.primary: ControllerNetwork | None = None
        if config.stage == "secondary" and config.primary_path is not None:
            self.primary = ControllerNetwork.load(config.primary_path)
            if self.primary.stage != "primary":
                raise InvalidArgument(f"{config.primary_path!r} is a {self.primary.stage} network")
        rules = trial_rules(config, self.primary)
        #: The layout the run's trials read: the run's own, or a secondary's primary's that
        #: extends it (SANE then evolves over the run's own inputs, and each network is
        #: relabelled for this layout: the same network, the added sensors unconnected).
        self.layout = rules.sensors
        self._widened = not same_sensors(self.layout, config.layout)
        if self._widened and config.polish_dense:
            raise InvalidArgument(
                f"polish_dense searches every input's weight, but this secondary reads only "
                f"its own sensors {config.layout.name!r} of its primary's layout "
                f"{self.layout.name!r}: use polish_dense=false, or sensors={self.layout.name!r}"
            )
        self.backend = make_run_backend(config, self.robot)
        #: The run after its last finished generation (what Ctrl-C checkpoints).
        self._progress: _Progress | None = None
        self.runner = TrialRunner(
            self.robot,
            rules,
            self.primary,
            self.backend,
            config.scenes,
        )
        self._test = test_trials(self.robot, config.seed, self.runner)
        self._validation = (
            validation_trials(self.robot, config.seed, self.runner)
            if config.select_on == "validation"
            else None
        )

    # ------------------------------------------------------------------ pieces
    def _labels(self, labels: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
        """SANE's gene labels for the layout the trials read (:attr:`layout`)."""
        if not self._widened:
            return labels
        return widen_labels(labels, self.config.layout, self.layout)

    def _network(self, batch: GenomeBatch, index: int) -> ControllerNetwork:
        cfg = self.config
        return ControllerNetwork(
            self._labels(batch.labels[index]),
            batch.weights[index],
            cfg.stage,
            {"sensors": self.layout.to_dict(), "mode": cfg.mode, "max_moves": cfg.max_moves},
            cfg.input_scale,
            cfg.output_scale,
        )

    def evaluate_generation(self, batch: GenomeBatch, generation: int) -> Outcomes:
        """Each network of the generation on its training trials (``trials_per_network``
        each; network ``i``'s trials are rows ``i * k .. i * k + k - 1``)."""
        cfg = self.config
        k = cfg.trials_per_network
        w_in, w_out = decode_neurons(
            self._labels(batch.labels), batch.weights, self.layout.n_inputs
        )
        w_in = w_in * cfg.input_scale if cfg.input_scale != 1.0 else w_in
        w_out = w_out * cfg.output_scale if cfg.output_scale != 1.0 else w_out
        w_in, w_out = (np.repeat(w_in, k, axis=0), np.repeat(w_out, k, axis=0))
        if isinstance(self.backend, SplitBackend):
            # Each worker draws its networks' trials itself (the same trials: each is drawn
            # from its own stream) and runs them; the parent only breeds.
            parts = self.backend.parallelism()
            chunks = [c for c in np.array_split(np.arange(len(batch)), parts) if len(c)]
            jobs = []
            for c in chunks:
                start, stop = int(c[0]), int(c[-1]) + 1
                rows = slice(start * k, stop * k)
                jobs.append((cfg, self.primary, generation, (start, stop), w_in[rows], w_out[rows]))
            return concat_outcomes(self.backend.call(draw_and_run, jobs))
        trials = training_trials(self.robot, cfg, generation, self.runner)
        return self.runner.run_matrices(w_in, w_out, trials, cfg.stage)

    def fitness(self, train: Outcomes, per_network: int | None = None) -> FloatArray:
        """Each network's fitness: the mean over its training trials (``per_network`` rows
        each; the run's ``trials_per_network`` if omitted) of the ``fitness`` rule's value (the
        paper's score by default), at most 0 for a collision under ``collision_voids``, less
        ``collision_penalty`` per collision."""
        cfg = self.config
        k = cfg.trials_per_network if per_network is None else per_network
        score = train.score
        if cfg.fitness == "log_distance":
            eps = cfg.fitness_eps_cm
            score = np.log((train.start_distance_cm + eps) / (train.final_distance_cm + eps))
        collided = train.outcome == OUTCOMES.index("collision")
        if cfg.collision_voids:
            score = np.where(collided, np.minimum(score, 0.0), score)
        if cfg.collision_penalty:
            score = score - cfg.collision_penalty * collided
        return score.reshape(-1, k).mean(axis=1)

    def test(self, net: ControllerNetwork) -> Outcomes:
        """A network on the run's 50 test trials (for a secondary: after the primary)."""
        return self.runner.run_matrices(net.w_in, net.w_out, self._test, net.stage)

    def validate(self, net: ControllerNetwork) -> Outcomes | None:
        """A network on the run's validation trials (``None`` unless ``select_on`` is
        ``"validation"``)."""
        if self._validation is None:
            return None
        return self.runner.run_matrices(net.w_in, net.w_out, self._validation, net.stage)

    def _start_test(
        self, net: ControllerNetwork, later: bool
    ) -> Callable[[], tuple[Outcomes, Outcomes | None]]:
        """:meth:`test_and_validate` of ``net``, started on a free worker process if ``later``
        (and one is free), else run now; returns the function that gives its results."""
        backend = self.backend
        if later and isinstance(backend, ProcessBackend):
            trials = self._test_trials()
            job = (self.config, self.primary, net.w_in, net.w_out, trials, net.stage)
            handle = backend.submit(run_on_worker, job)
            if handle is not None:
                n = len(self._test)

                def results() -> tuple[Outcomes, Outcomes | None]:
                    out = handle()
                    if self._validation is None:
                        return out, None
                    return _rows(out, slice(0, n)), _rows(out, slice(n, None))

                return results
        done = self.test_and_validate(net)
        return lambda: done

    def _test_trials(self) -> TrialSet:
        """The run's test trials, then its validation trials (if any), as one set."""
        if self._validation is None:
            return self._test
        return TrialSet(
            np.concatenate([self._test.placement, self._validation.placement]),
            np.concatenate([self._test.start_q, self._validation.start_q]),
            np.concatenate([self._test.target, self._validation.target]),
        )

    def test_and_validate(self, net: ControllerNetwork) -> tuple[Outcomes, Outcomes | None]:
        """:meth:`test` and :meth:`validate` as one batch of trials (the same results: every
        trial's result is independent of its batch; one batch costs half the loop overhead)."""
        if self._validation is None:
            return self.test(net), None
        out = self.runner.run_matrices(net.w_in, net.w_out, self._test_trials(), net.stage)
        n = len(self._test)
        return _rows(out, slice(0, n)), _rows(out, slice(n, None))

    def close(self) -> None:
        """Stop the rollout workers (if any)."""
        self.backend.close()

    def final_evaluation(self, net: ControllerNetwork) -> Report:
        """The design §5 protocol for a network (a secondary runs after the fixed primary), on
        the run's rollout back-end (the same report as :func:`oscar_kit.evaluate`)."""
        from oscar_kit.rollout.evaluate import evaluate_networks

        # The primary's rules (the secondary runs at its own step limit), at the task's move
        # budget (a run may evolve under another: evolve_moves).
        rules = self.runner.rules.replace(max_moves=self.config.max_moves)
        if net.stage == "primary":  # the reflex may have turned its sensors (reflex_sensors)
            rules = rules.replace(sensors=net.layout)
        runner = self.runner
        where: dict[str, Any] = {}
        if self.config.scenes != "paper":  # the benchmark's held-out test scenes
            tests = list(runner.test_scenes)
            where = {"scenes": [runner.scenes[k] for k in tests], "scene_offset": tests[0]}
        if net.stage == "secondary" and self.primary is not None:
            return evaluate_networks(
                self.primary, net, robot=self.robot, backend=self.backend, rules=rules, **where
            )
        return evaluate_networks(net, robot=self.robot, backend=self.backend, rules=rules, **where)

    def _search(
        self, stage: type[Polish], best: ControllerNetwork, progress: bool, stop_after: int | None
    ) -> tuple[ControllerNetwork | None, int]:
        """A CMA-ES stage after SANE (:class:`~oscar_kit.evolution.polish.Polish` or
        :class:`~oscar_kit.evolution.reflex.Reflex`) from ``best``; ``None`` if
        ``stop_after`` ended it early, and the stage's generations done in this call. Its
        history goes to ``<name>_history.csv``, its settings into the network's metadata."""
        search = stage(self.config, self.runner, best, self.fitness, self.out_dir)
        point, rows, generation, finished = search.run(progress, stop_after)
        history = self.out_dir / f"{search.name}_history.csv"
        tmp = temporary_path(history)
        with tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, history)
        if not finished:
            return None, search.done
        meta = dict(search.start.metadata)
        # The kept mean's selection scores: the best so far, or (reflex_keep="last") the last.
        scored = "best_" if search.keep == "best" else "select_"
        meta[search.name] = {
            **search.settings,
            **({"reflex_keep": search.keep} if search.name == "reflex" else {}),
            "kept_generation": generation,
            "sane_generation": best.metadata.get("generation"),
            "selection": {k: v for k, v in rows[-1].items() if k.startswith(scored)},
        }
        return search.network(point, meta), search.done

    def _metadata(self, generation: int, test: dict[str, float]) -> dict[str, Any]:
        from oscar_kit import __version__

        return {
            "name": f"sane-{self.config.stage}-{self.config.mode}-seed{self.config.seed}",
            "stage": self.config.stage,
            "step_limit_deg": self.config.step_limit_deg,
            "mode": self.config.mode,
            "max_moves": self.config.max_moves,
            "joint_limits": self.config.joint_limits,
            "sensors": self.layout.to_dict(),
            **({"evolved_sensors": self.config.layout.to_dict()} if self._widened else {}),
            "input_scale": self.config.input_scale,
            "output_scale": self.config.output_scale,
            **({"full_step_at": c} if (c := self.config.full_step_at) != 1.0 else {}),
            "seed": self.config.seed,
            "generation": generation,
            "test": test,
            "primary": self.config.primary_path,
            "primary_digest": None if self.primary is None else network_digest(self.primary),
            "provenance": self._provenance(__version__),
        }

    def _provenance(self, version: str) -> dict[str, Any]:
        """The command that started the run and its source revision; the commands that
        resumed it, if any, with theirs; this version and the packages'."""
        first, *later = self._commands
        out: dict[str, Any] = {
            "command": first["command"],
            "oscar_kit_version": version,
            "git": first["git"],
            "packages": package_versions(),
        }
        if not self._first_recorded:
            out["started_by"] = "not recorded (the run's checkpoint predates the record)"
        if later:
            out["resumed_by"] = later
        return out

    def _read_commands(self) -> None:
        """Put the commands recorded in the folder before this one (a resume)."""
        path = self.out_dir / COMMANDS
        if not path.is_file():
            # A checkpoint written before runs kept their commands: the first is unknown.
            self._first_recorded = False
            return
        try:
            saved = json.loads(path.read_text())
            before = [
                {"command": str(c["command"]), "git": str(c["git"])} for c in saved["commands"]
            ]
            first_recorded = bool(saved.get("first_recorded", True))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise FileFormatError(f"{str(path)!r} is damaged: {exc!r}") from exc
        self._commands = [*before, *self._commands[-1:]]
        self._first_recorded = first_recorded

    # ------------------------------------------------------------------ files
    def _save_checkpoint(self, progress: _Progress, elapsed: float) -> None:
        arrays = {f"sane_{k}": v for k, v in progress.state.to_arrays().items()}
        if progress.best is not None:
            arrays["best_labels"] = progress.best.labels
            arrays["best_weights"] = progress.best.weights
        meta = {
            "format": "oscar_kit.EvolutionCheckpoint",
            "version": _FORMAT_VERSION,
            "config": self.config.to_dict(),
            "history": progress.history,
            "best_generation": progress.best_generation,
            "best_metrics": progress.best_metrics,
            "elapsed_s": elapsed,
            "primary_digest": None if self.primary is None else network_digest(self.primary),
        }
        tmp = temporary_path(self.out_dir / CHECKPOINT, ".npz")
        arrays["meta"] = np.array(json.dumps(meta))
        try:
            np.savez(tmp, **arrays)  # type: ignore[arg-type]
            os.replace(tmp, self.out_dir / CHECKPOINT)
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()

    def _load_checkpoint(self) -> tuple[_Progress, float]:
        path = self.out_dir / CHECKPOINT
        if not path.is_file():
            raise FileFormatError(f"no checkpoint to resume from: {str(path)!r}")
        data = read_npz(path, "checkpoint")
        meta = read_npz_meta(data, path, "checkpoint")
        if (
            meta.get("format") != "oscar_kit.EvolutionCheckpoint"
            or meta.get("version") != _FORMAT_VERSION
        ):
            raise FileFormatError(
                f"{str(path)!r} is not an oscar_kit evolution checkpoint (v{_FORMAT_VERSION})"
            )
        if not isinstance(meta.get("config"), dict) or not self.config.same_run(meta["config"]):
            raise InvalidArgument(
                f"the checkpoint in {str(self.out_dir)!r} belongs to another run "
                f"({meta.get('config')}); use another --out or the same settings"
            )
        digest = None if self.primary is None else network_digest(self.primary)
        if meta.get("primary_digest", digest) != digest:
            raise InvalidArgument(
                f"the checkpoint in {str(self.out_dir)!r} was evolved after another primary "
                f"network than {self.config.primary_path!r} holds now; start afresh "
                "(--overwrite) or use another --out"
            )
        try:
            state = SANEState.from_arrays(data, prefix="sane_").check(self.config.params)
            best = None
            if "best_labels" in data:
                best = ControllerNetwork(
                    np.array(data["best_labels"]),
                    np.array(data["best_weights"]),
                    self.config.stage,
                    self._metadata(meta["best_generation"], meta["best_metrics"]),
                    self.config.input_scale,
                    self.config.output_scale,
                )
            history = list(meta["history"])
            best_generation = int(meta["best_generation"])
            best_metrics = dict(meta["best_metrics"])
            elapsed = float(meta["elapsed_s"])
        except OscarError as exc:
            raise FileFormatError(f"checkpoint {str(path)!r} is damaged: {exc}") from exc
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise FileFormatError(f"checkpoint {str(path)!r} is damaged: {exc!r}") from exc
        if len(history) != state.generation:
            raise FileFormatError(
                f"checkpoint {str(path)!r} is damaged: {len(history)} generations of history "
                f"for a population at generation {state.generation}"
            )
        return _Progress(state, history, best, best_generation, best_metrics), elapsed

    def _write_history(self, history: list[dict[str, float]]) -> None:
        _atomic_write_text(self.out_dir / "history.json", json.dumps(history, indent=1))
        tmp = temporary_path(self.out_dir / "history.csv")
        with tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(HISTORY_COLUMNS))
            writer.writeheader()
            writer.writerows(history)
        os.replace(tmp, self.out_dir / "history.csv")

    # ------------------------------------------------------------------ loop
    def run(
        self,
        resume: bool = False,
        callbacks: Sequence[Callable[[dict[str, float]], None]] = (),
        stop_after: int | None = None,
        *,
        overwrite: bool = False,
    ) -> RunResult:
        """Evolve to ``config.generations`` generations (continuing a checkpoint if ``resume``).

        The output folder is owned by this run while it runs (an exclusive lock: a second run
        into the same folder is refused with :class:`~oscar_kit.errors.FolderLocked`). A folder
        that already holds a run is refused (:class:`~oscar_kit.errors.RunExists`) unless
        ``resume`` (continue it; refused, with nothing in the folder changed, if its checkpoint
        belongs to other settings) or ``overwrite`` (replace it). ``KeyboardInterrupt`` (Ctrl-C)
        writes a checkpoint of the generations done, then propagates.

        ``stop_after`` ends the loop after that many generations of this call (without the final
        evaluation): it stands for a killed run in tests. The rollout workers are stopped when
        the call returns or raises.
        """
        if resume and overwrite:
            raise InvalidArgument("resume and overwrite exclude each other")
        self.out_dir = check_output_dir(self.out_dir, "output folder")
        try:
            with FolderLock(self.out_dir, "evolution run"):
                held = [n for n in RUN_FILES if (self.out_dir / n).exists()]
                if held and not resume and not overwrite:
                    raise RunExists(
                        f"{str(self.out_dir)!r} already holds a run ({', '.join(held)}); "
                        "continue it with --resume (resume=True) or replace it with "
                        "--overwrite (overwrite=True)"
                    )
                if overwrite:
                    for name in held:
                        (self.out_dir / name).unlink()
                return self._run(resume, callbacks, stop_after)
        finally:
            self.close()

    def _run(
        self,
        resume: bool,
        callbacks: Sequence[Callable[[dict[str, float]], None]],
        stop_after: int | None,
    ) -> RunResult:
        cfg = self.config
        elapsed = 0.0
        if resume and (self.out_dir / CHECKPOINT).is_file():
            self._read_commands()
            progress, elapsed = self._load_checkpoint()
        elif resume:
            raise FileFormatError(f"--resume: no checkpoint in {str(self.out_dir)!r}")
        else:
            state = self.sane.init(np.random.default_rng([cfg.seed, 0, 0]))
            progress = _Progress(state, [], None, -1, {})
        # Written only now that a checkpoint to resume (if any) has been accepted.
        _atomic_write_text(self.out_dir / "config.json", json.dumps(cfg.to_dict(), indent=1))
        commands = {"commands": self._commands, "first_recorded": self._first_recorded}
        _atomic_write_text(self.out_dir / COMMANDS, json.dumps(commands, indent=1))
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(
                total=cfg.generations,
                initial=progress.state.generation,
                desc=f"evolve {cfg.stage}/{cfg.mode}",
                unit="gen",
                file=sys.stderr,
            )
        started = time.perf_counter() - elapsed
        try:
            return self._loop(progress, started, bar, callbacks, stop_after)
        except (KeyboardInterrupt, WorkerLost):
            # Ctrl-C (or SIGTERM, which the CLI turns into KeyboardInterrupt), or a rollout
            # worker lost for good: keep every generation done so far, then let it propagate.
            if bar is not None:
                bar.close()
            if self._progress is not None:
                self._save_checkpoint(self._progress, time.perf_counter() - started)
                self._write_history(self._progress.history)
            raise

    def _loop(
        self,
        progress: _Progress,
        started: float,
        bar: Any,
        callbacks: Sequence[Callable[[dict[str, float]], None]],
        stop_after: int | None,
    ) -> RunResult:
        cfg = self.config
        state, history, best, best_generation, best_metrics = progress
        history = list(history)
        evaluations = int(history[-1]["evaluations"]) if history else 0
        moves = int(history[-1]["moves"]) if history else 0
        done_here = 0
        self._progress = progress
        seen: dict[str, Any] = {}

        def evaluate(batch: GenomeBatch, generation: int) -> FloatArray:
            seen["train"] = self.evaluate_generation(batch, generation)
            return self.fitness(seen["train"])

        def record(info: Generation) -> None:
            seen["info"] = info

        # With worker processes and rollouts whose cost barely shrinks with the batch (the
        # numpy lock-step loop, e.g. full-arm mode), generation g's champion is tested on a
        # worker while the next generation trains here, unsplit (the same results: the test
        # does not feed the breeding). Where a batch's cost is per trial (the fused loop),
        # the generation is split over the processes instead and tested before the next.
        pipeline = (
            isinstance(self.backend, ProcessBackend)
            and stop_after is None
            and not self.backend.per_trial_cost(self.runner.rules)
        )
        tally = {"evaluations": evaluations, "moves": moves, "done": done_here}
        kept: dict[str, Any] = {
            "best": best,
            "best_generation": best_generation,
            "best_metrics": best_metrics,
        }

        def finish(pending: _Pending) -> RunResult | None:
            """Record a tested generation: history, best so far, checkpoint."""
            g, info, train, net, tests, new_state = pending
            tested, validated = tests()
            fitness, champion = info.fitness, info.best_index
            metrics = _trial_metrics(tested)
            if validated is not None:
                metrics.update({f"validation_{k}": v for k, v in _trial_metrics(validated).items()})
            key = "mean_distance_cm" if validated is None else "validation_mean_distance_cm"
            if kept["best"] is None or metrics[key] < kept["best_metrics"][key]:
                kept["best"] = replace_network(net, self._metadata(g, metrics))
                kept["best_generation"], kept["best_metrics"] = g, metrics
            tally["evaluations"] += len(train.score) + len(self._test)
            tally["moves"] += int(train.moves.sum() + tested.moves.sum())
            if validated is not None:
                tally["evaluations"] += len(validated.score)
                tally["moves"] += int(validated.moves.sum())
            best_metrics = kept["best_metrics"]
            row = {
                "generation": g,
                "best_train_score": float(fitness[champion]),
                "mean_train_score": float(np.nanmean(fitness)),
                "test_mean_distance_cm": metrics["mean_distance_cm"],
                "test_pct_within_10cm": metrics["pct_within_10cm"],
                "test_pct_collision": metrics["pct_collision"],
                "best_so_far_mean_distance_cm": best_metrics["mean_distance_cm"],
                "best_so_far_pct_within_10cm": best_metrics["pct_within_10cm"],
                "best_so_far_pct_collision": best_metrics["pct_collision"],
                "evaluations": tally["evaluations"],
                "moves": tally["moves"],
                "wall_time_s": time.perf_counter() - started,
            }
            history.append(row)
            self._progress = _Progress(
                new_state, list(history), kept["best"], kept["best_generation"], best_metrics
            )
            for callback in callbacks:
                callback(row)
            if bar is not None:
                bar.set_postfix(best_cm=f"{best_metrics['mean_distance_cm']:.1f}", refresh=False)
                bar.update(1)
            tally["done"] += 1
            last = new_state.generation == cfg.generations
            stopping = stop_after is not None and tally["done"] >= stop_after
            if last or new_state.generation % cfg.checkpoint_every == 0 or stopping:
                self._save_checkpoint(self._progress, time.perf_counter() - started)
                self._write_history(history)
            if stopping and not last:
                if bar is not None:
                    bar.close()
                if kept["best"] is None:
                    raise InvalidArgument("the run has no generations to report")
                return RunResult(
                    self.out_dir, history, kept["best"], kept["best_generation"], None, new_state
                )
            return None

        pending: _Pending | None = None
        while state.generation < cfg.generations:
            g = state.generation
            # One generation of SANE's own loop: ask, evaluate, tell (seeded by run and
            # generation); the champion's test is then started, and recorded in finish().
            new_state = self.sane.run(evaluate, 1, cfg.seed, state=state, callbacks=[record])
            info, train = seen["info"], seen["train"]
            net = self._network(info.networks, info.best_index)
            if pending is not None:
                finish(pending)
                pending = None
            later = pipeline and new_state.generation < cfg.generations
            pending = _Pending(g, info, train, net, self._start_test(net, later), new_state)
            state = new_state
            if not pipeline:
                stopped = finish(pending)
                pending = None
                if stopped is not None:
                    return stopped
        if pending is not None:
            finish(pending)
        best, best_generation = kept["best"], kept["best_generation"]
        if bar is not None:
            bar.close()
        if best is None:
            raise InvalidArgument("the run has no generations to report")
        # stop_after counts the generations of this call: SANE's first, then the polish's,
        # then the reflex's. SANE's own best is kept as sane_best.npz, the polished one as
        # polished.npz when a reflex follows.
        left = None if stop_after is None else stop_after - tally["done"]
        stages = ((Polish, cfg.polish_generations), (Reflex, cfg.reflex_generations))
        for stage, generations in stages:
            if not generations:
                continue
            best.save(self.out_dir / ("sane_best.npz" if stage is Polish else "polished.npz"))
            found = None
            if left != 0:
                found, done = self._search(stage, best, bar is not None, left)
                left = None if left is None else left - done
            if found is None:
                return RunResult(self.out_dir, history, best, best_generation, None, state)
            best = found
        best.save(self.out_dir / "best.npz")
        report = None
        if cfg.final_protocol:
            report = self.final_evaluation(best)
            _atomic_write_text(
                self.out_dir / "final_report.json", json.dumps(report.to_dict(), indent=1)
            )
        self._write_history(history)
        return RunResult(self.out_dir, history, best, best_generation, report, state)


def make_run_backend(config: EvolutionConfig, robot: Oscar6) -> RolloutBackend:
    """The rollout back-end of a run's settings (batched, processes or Ray), over the run's
    scenes (:func:`~oscar_kit.evolution.trials.run_scenes`)."""
    scenes = None if config.scenes == "paper" else list(run_scenes(config.scenes)[0])
    if config.ray_address is not None:
        address = None if config.ray_address == "local" else config.ray_address
        return RayBackend(robot, scenes, workers=config.workers, address=address)
    if config.workers > 1:
        return ProcessBackend(robot, scenes, workers=config.workers)
    return BatchedBackend(robot, scenes)


def replace_network(net: ControllerNetwork, metadata: dict[str, Any]) -> ControllerNetwork:
    """A copy of ``net`` with new metadata."""
    return ControllerNetwork(
        net.labels.copy(),
        net.weights.copy(),
        net.stage,
        metadata,
        net.input_scale,
        net.output_scale,
    )


def _rows(outcomes: Outcomes, rows: slice) -> Outcomes:
    """The results of some of the trials."""
    return Outcomes(
        outcomes.score[rows],
        outcomes.final_distance_cm[rows],
        outcomes.outcome[rows],
        outcomes.moves[rows],
        outcomes.final_q[rows],
        outcomes.start_distance_cm[rows],
    )


def _trial_metrics(outcomes: Outcomes) -> dict[str, float]:
    """Mean final distance [cm], % within 10 cm and % collisions of a set of trials."""
    return {
        "mean_distance_cm": float(outcomes.final_distance_cm.mean()),
        "pct_within_10cm": float(100 * np.mean(outcomes.final_distance_cm < 10.0)),
        "pct_collision": float(100 * np.mean(outcomes.outcome == OUTCOMES.index("collision"))),
    }


def generations_to(history: Sequence[dict[str, float]], threshold_cm: float = 10.0) -> int | None:
    """First generation whose best-so-far mean test distance is below ``threshold_cm``."""
    for row in history:
        if row["best_so_far_mean_distance_cm"] < threshold_cm:
            return int(row["generation"])
    return None
