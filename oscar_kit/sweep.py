"""Experiment runner: a grid of named settings × seeds of evolution runs, one tidy table.

Researchers compare variants of a recipe over seeds (one setting of the reach task spans 16% to
53% within 10 cm across seeds, so a single run says little). A :class:`Sweep` holds a base
:class:`~oscar_kit.evolution.EvolutionConfig`, named variants (each a dict of fields that
override the base, e.g. ``{"input_scale": 0.1}`` or ``{"params": {"n_neurons": 800}}``) and a
list of seeds. :meth:`Sweep.run` runs every (variant, seed) as one
:class:`~oscar_kit.evolution.EvolutionRun` in ``out_dir/<variant>/seed<s>/``:

* on local worker processes (``workers``, one whole run per process, rollouts batched inside),
  or as Ray tasks (``ray_address``); where a run executes changes none of its numbers;
* resumably: a finished run (its ``final_report.json`` present) is read, not re-run; a run with
  a checkpoint continues from it; the grid is written to ``sweep.json`` first, and a folder
  that holds another grid is refused unless this one only adds seeds or variants to it (more
  seeds of the same variants, as an exploration grows to a reported number);
* with a progress bar over runs.

It writes ``runs.csv`` (one row per run: the best network on the *validation* protocol, the
test protocol's rules on training targets, which is what a variant should be chosen by; the
final test-protocol numbers, which only report; generations to 10 cm, trials used, wall
time), ``history.csv`` (one row per run and generation), ``summary.csv``
(mean and standard deviation per variant) and ``comparison.png`` (best-so-far mean test
distance per generation, mean ± std per variant, and the final protocol numbers).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
from collections.abc import Generator, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from oscar_kit.errors import FileFormatError, InvalidArgument
from oscar_kit.evolution import CHECKPOINT, EvolutionConfig, EvolutionRun, generations_to
from oscar_kit.evolution.polish import CHECKPOINT as POLISH_CHECKPOINT
from oscar_kit.evolution.reflex import CHECKPOINT as REFLEX_CHECKPOINT
from oscar_kit.evolution.run import POLISH_HISTORY, REFLEX_HISTORY
from oscar_kit.sane import SANEParams

SWEEP_FORMAT = "oscar_kit.Sweep"
#: Per-run columns of ``runs.csv`` taken from the final protocol report.
REPORT_COLUMNS = (
    "pct_within_10cm",
    "pct_within_1cm",
    "pct_collision",
    "pct_illegal",
    "pct_stopped",
    "pct_max_moves",
    "mean_final_distance_cm",
    "median_final_distance_cm",
    "mean_moves",
    "n_trials",
)
#: Per-run columns of the validation protocol (the test protocol's rules on the first 100
#: training targets, :func:`oscar_kit.evaluation.validation_targets`): what to choose by.
VALIDATION_COLUMNS = ("val_pct_within_10cm", "val_pct_collision", "val_mean_final_distance_cm")
RUN_COLUMNS = (
    "variant",
    "seed",
    *VALIDATION_COLUMNS,
    *REPORT_COLUMNS,
    "best_generation",
    "generations_to_10cm",
    "best_so_far_at_100_cm",
    "best_so_far_final_cm",
    "trials_used",
    "wall_time_s",
)
#: Columns averaged per variant in ``summary.csv``.
SUMMARY_COLUMNS = (
    *VALIDATION_COLUMNS,
    "pct_within_10cm",
    "pct_collision",
    "pct_illegal",
    "mean_final_distance_cm",
    "best_so_far_at_100_cm",
    "trials_used",
    "wall_time_s",
)
_CONFIG_FIELDS = {f.name for f in fields(EvolutionConfig)}
_PARAM_FIELDS = {f.name for f in fields(SANEParams)}
#: Fields a variant may not set: they belong to the sweep (seed) or change no result.
_RESERVED = {"seed", "workers", "ray_address"}


def config_from_dict(settings: Mapping[str, Any]) -> EvolutionConfig:
    """An :class:`EvolutionConfig` from a plain dict (``params`` as a nested dict).

    Raises:
        InvalidArgument: An unknown field, listing the valid ones, or an invalid value.
    """
    data = dict(settings)
    unknown = sorted(set(data) - _CONFIG_FIELDS)
    if unknown:
        raise InvalidArgument(
            f"unknown evolution setting(s) {unknown}; valid: {sorted(_CONFIG_FIELDS)}"
        )
    params = data.pop("params", None)
    if isinstance(params, SANEParams):
        data["params"] = params
    elif params is not None:
        if not isinstance(params, Mapping):
            raise InvalidArgument(f"params must be a dict of SANE parameters, got {params!r}")
        bad = sorted(set(params) - _PARAM_FIELDS)
        if bad:
            raise InvalidArgument(
                f"unknown SANE parameter(s) {bad}; valid: {sorted(_PARAM_FIELDS)}"
            )
        data["params"] = SANEParams(**params)
    try:
        return EvolutionConfig(**data)
    except TypeError as exc:
        raise InvalidArgument(f"invalid evolution settings {settings!r}: {exc}") from exc


def merge_settings(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``override`` on top; ``params`` dicts merge key by key."""
    out = dict(base)
    for key, value in override.items():
        if key == "params" and isinstance(out.get("params"), Mapping):
            out["params"] = {**out["params"], **dict(value)}
        else:
            out[key] = value
    return out


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its variant, seed, settings and folder, and the command recorded
    as the provenance of its networks (``oscar-kit sweep ...`` if empty)."""

    variant: str
    seed: int
    config: EvolutionConfig
    out_dir: Path
    command: str = ""


def _execute(spec: RunSpec) -> dict[str, Any]:
    """Run (or resume, or read) one run; returns its row and history. Top-level: picklable.

    In a sweep worker that has been interrupted, it refuses to start: a pool hands a freed
    worker the run queued behind the one the interrupt stopped, which a cancel cannot take
    back."""
    if _WORKER_INTERRUPTED:
        raise KeyboardInterrupt(f"the sweep was interrupted before run {spec.out_dir} started")
    return _run_or_read(spec)


def _run_or_read(spec: RunSpec) -> dict[str, Any]:
    out = spec.out_dir
    report_path = out / "final_report.json"
    config_path = out / "config.json"
    if report_path.is_file() and (out / "history.json").is_file():
        history = json.loads((out / "history.json").read_text())
        saved = json.loads(config_path.read_text())
        same = spec.config.same_run(saved) and spec.config.same_reflex(saved)
        if same and len(history) == spec.config.generations and _same_primary(spec):
            return _row(spec, history, json.loads(report_path.read_text()))
    saved_config = json.loads(config_path.read_text()) if config_path.is_file() else None
    if saved_config is not None and not spec.config.same_reflex(saved_config):
        # Other polish or reflex settings: SANE's part resumes; the reflex (and, if its settings
        # changed, the polish) starts again from the network before it, unless it only runs
        # longer (its checkpoint then continues, as a search asked for that length would).
        stale = []
        if not spec.config.extends_reflex(saved_config):
            stale += [REFLEX_CHECKPOINT, REFLEX_HISTORY]
        if not spec.config.extends_polish(saved_config):
            stale += [POLISH_CHECKPOINT, POLISH_HISTORY]
        for name in stale:
            (out / name).unlink(missing_ok=True)
    command = spec.command or f"oscar-kit sweep (variant {spec.variant}, seed {spec.seed})"
    run = EvolutionRun(spec.config, out, progress=False, command=command)
    # The sweep owns its run folders: a run is resumed from its checkpoint, or, if it left
    # none (killed before its first), started afresh over what it left.
    resume = (out / CHECKPOINT).is_file() and _same_primary(spec)
    # Its best network is about to change (e.g. a polish added to a finished run): its old
    # report must not pass for the new one's if this run is killed before it ends.
    for name in ("validation.json", "final_report.json"):
        (out / name).unlink(missing_ok=True)
    result = run.run(resume=resume, overwrite=not resume)
    if result.final_report is None:
        raise InvalidArgument(f"run {out} produced no final report")
    return _row(spec, result.history, result.final_report.to_dict())


def _row(spec: RunSpec, history: list[dict[str, float]], report: dict[str, Any]) -> dict[str, Any]:
    to10 = generations_to(history, 10.0)
    at100 = history[min(99, len(history) - 1)]["best_so_far_mean_distance_cm"]
    row: dict[str, Any] = {"variant": spec.variant, "seed": spec.seed}
    row.update(_validation(spec))
    row.update({k: report[k] for k in REPORT_COLUMNS})
    row.update(
        {
            "best_generation": _best_generation(spec.out_dir),
            "generations_to_10cm": "" if to10 is None else to10,
            "best_so_far_at_100_cm": at100,
            "best_so_far_final_cm": history[-1]["best_so_far_mean_distance_cm"],
            "trials_used": int(history[-1]["evaluations"]) + polish_trials_used(spec.config),
            "wall_time_s": float(history[-1]["wall_time_s"]) + _polish_wall(spec.out_dir),
        }
    )
    return {"row": row, "history": history}


def _same_primary(spec: RunSpec) -> bool:
    """Whether a secondary run's folder was evolved after the primary its settings name now
    (a re-run primary, e.g. one polished since, makes its secondary stale)."""
    if spec.config.stage != "secondary" or spec.config.primary_path is None:
        return True
    from oscar_kit.files import read_npz, read_npz_meta
    from oscar_kit.network import ControllerNetwork, network_digest

    path = spec.out_dir / CHECKPOINT
    if not path.is_file():
        return False
    try:
        saved = read_npz_meta(read_npz(path, "checkpoint"), path, "checkpoint")
    except FileFormatError:
        return False
    primary = ControllerNetwork.load(spec.config.primary_path)
    return bool(saved.get("primary_digest") == network_digest(primary))


def polish_trials_used(config: EvolutionConfig) -> int:
    """Trials a run's polish and reflex stages make: their candidates' training trials and the
    selection trials (the start network, then every ``polish_select_every`` generations and
    the last)."""
    used = 0
    stages = (
        (config.polish_generations, config.polish_popsize, config.polish_trials),
        (config.reflex_generations, config.reflex_candidates, config.reflex_trial_count),
    )
    for g, popsize, trials in stages:
        if g:
            points = 1 + -(-g // config.polish_select_every)
            used += g * popsize * trials
            used += points * config.polish_select_trials
    return used


def _polish_wall(out: Path) -> float:
    """The polish and reflex stages' wall time [s] (0 without them)."""
    wall = 0.0
    for name in (POLISH_HISTORY, REFLEX_HISTORY):
        path = out / name
        if path.is_file():
            with path.open() as fh:
                rows = list(csv.DictReader(fh))
            wall += float(rows[-1]["wall_time_s"]) if rows else 0.0
    return wall


def _validation(spec: RunSpec) -> dict[str, float]:
    """The run's best network on the validation protocol (cached in ``validation.json``)."""
    from oscar_kit.evaluation import validation_targets
    from oscar_kit.network import ControllerNetwork
    from oscar_kit.rollout.evaluate import evaluate_networks

    path = spec.out_dir / "validation.json"
    if path.is_file():
        return {k: float(v) for k, v in json.loads(path.read_text()).items()}
    best = ControllerNetwork.load(spec.out_dir / "best.npz")
    if best.stage == "secondary":
        primary = ControllerNetwork.load(str(spec.config.primary_path))
        report = evaluate_networks(
            primary, best, mode=spec.config.mode, targets=validation_targets()
        )
    else:
        report = evaluate_networks(best, mode=spec.config.mode, targets=validation_targets())
    values = {
        "val_pct_within_10cm": report.pct_within_10cm,
        "val_pct_collision": report.pct_collision,
        "val_mean_final_distance_cm": report.mean_final_distance_cm,
    }
    _atomic_write(path, json.dumps(values))
    return values


def _best_generation(out: Path) -> int:
    from oscar_kit.network import ControllerNetwork

    return int(ControllerNetwork.load(out / "best.npz").metadata.get("generation", -1))


class Sweep:
    """A grid of named variants × seeds of evolution runs (see the module docstring).

    Args:
        variants: Variant name → settings that override ``base`` (fields of
            :class:`~oscar_kit.evolution.EvolutionConfig`; ``params`` a dict of
            :class:`~oscar_kit.sane.SANEParams` fields). Names are folder names: letters,
            digits, ``-``, ``_`` and ``.``.
        seeds: The seeds every variant runs with.
        out_dir: The sweep's folder.
        base: Settings every variant starts from (the defaults of ``EvolutionConfig`` if
            omitted).
        workers: Runs executed at once in local processes (1: one after another here).
        ray_address: Run each run as a Ray task instead: ``"local"`` starts a local instance
            on 127.0.0.1 with ``workers`` CPUs, ``"auto"`` or ``"HOST:PORT"`` attach.

    Raises:
        InvalidArgument: No variants or seeds, a bad name, a reserved or unknown field, or an
            invalid value (every variant's settings are checked before anything runs).
    """

    def __init__(
        self,
        variants: Mapping[str, Mapping[str, Any]],
        seeds: Iterable[int],
        out_dir: str | Path,
        *,
        base: Mapping[str, Any] | None = None,
        workers: int = 1,
        ray_address: str | None = None,
    ) -> None:
        if not variants:
            raise InvalidArgument("a sweep needs at least one variant")
        self.seeds = _check_seeds(seeds)
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise InvalidArgument(f"workers must be a positive integer, got {workers!r}")
        self.workers = workers
        self.ray_address = ray_address
        self.out_dir = Path(out_dir)
        self.base = dict(base or {})
        self.variants = {str(k): dict(v) for k, v in variants.items()}
        for name, override in self.variants.items():
            if not name or not all(c.isalnum() or c in "-_." for c in name) or name[0] == ".":
                raise InvalidArgument(
                    f"variant name {name!r} must be non-empty and use only letters, digits, "
                    "'-', '_' and '.' (it names a folder)"
                )
            reserved = sorted(_RESERVED & (set(override) | set(self.base)))
            if reserved:
                raise InvalidArgument(
                    f"variant {name!r}: {reserved} are set by the sweep, not by a variant"
                )
        self.specs = [
            RunSpec(
                name,
                seed,
                config_from_dict({**merge_settings(self.base, override), "seed": seed}),
                self.out_dir / name / f"seed{seed}",
            )
            for name, override in self.variants.items()
            for seed in self.seeds
        ]

    def describe(self) -> dict[str, Any]:
        """The grid as JSON-serialisable data (what ``sweep.json`` holds)."""
        return {
            "format": SWEEP_FORMAT,
            "version": 1,
            "base": self.base,
            "variants": self.variants,
            "seeds": list(self.seeds),
        }

    def _claim_folder(self) -> None:
        from oscar_kit.files import check_output_dir

        check_output_dir(self.out_dir)
        path = self.out_dir / "sweep.json"
        mine = self.describe()
        if path.is_file():
            try:
                theirs = json.loads(path.read_text())
            except (OSError, ValueError) as exc:
                raise FileFormatError(f"cannot read {str(path)!r}: {exc}") from exc
            mine = json.loads(json.dumps(mine))
            if theirs == mine:
                return
            why = _grid_change(theirs, mine)
            if why:
                raise InvalidArgument(
                    f"{str(self.out_dir)!r} holds another sweep ({path.name}: {why}); a "
                    "sweep's folder takes more seeds or more variants of its grid, nothing "
                    "else: use another folder or the same grid"
                )
        _atomic_write(path, json.dumps(mine, indent=1))

    def run(self, *, progress: bool = True) -> list[dict[str, Any]]:
        """Run (or resume) every run; write the tables and the figure; return ``runs.csv``'s
        rows in grid order (variants, then seeds)."""
        self._claim_folder()
        results = run_specs(
            self.specs,
            workers=self.workers,
            ray_address=self.ray_address,
            progress=progress,
            desc="sweep",
        )
        self._write_tables(results)
        write_comparison_figure(self.out_dir / "comparison.png", results, list(self.variants))
        return [r["row"] for r in results]

    def _write_tables(self, ordered: Sequence[dict[str, Any]]) -> None:
        rows = [r["row"] for r in ordered]
        _write_csv(self.out_dir / "runs.csv", RUN_COLUMNS, rows)
        history_rows = []
        for result in ordered:
            for h in result["history"]:
                history_rows.append(
                    {"variant": result["row"]["variant"], "seed": result["row"]["seed"], **h}
                )
        columns = ["variant", "seed"] + [c for c in history_rows[0] if c not in ("variant", "seed")]
        _write_csv(self.out_dir / "history.csv", columns, history_rows)
        _write_csv(
            self.out_dir / "summary.csv",
            ("variant", "n_seeds", *(f"{c}_{s}" for c in SUMMARY_COLUMNS for s in ("mean", "std"))),
            summarize_runs(rows, list(self.variants)),
        )


def _grid_change(theirs: object, mine: dict[str, Any]) -> str:
    """Why the grid ``mine`` cannot take over the folder of the grid ``theirs`` (both as
    ``sweep.json`` holds them), or ``""`` if it only adds seeds or variants to it."""
    if not isinstance(theirs, dict) or any(theirs.get(k) != mine[k] for k in ("format", "version")):
        return "not this version's sweep format"
    if theirs.get("base") != mine["base"]:
        return "the base settings differ"
    variants, seeds = theirs.get("variants"), theirs.get("seeds")
    if not isinstance(variants, dict) or not isinstance(seeds, list):
        return "no variants or seeds"
    changed = sorted(
        k for k, v in variants.items() if k in mine["variants"] and mine["variants"][k] != v
    )
    if changed:
        return f"variants {changed} have other settings"
    dropped = sorted(set(variants) - set(mine["variants"]))
    if dropped:
        return f"this grid leaves out its variants {dropped}"
    left = [s for s in seeds if s not in mine["seeds"]]
    if left:
        return f"this grid leaves out its seeds {left}"
    return ""


def run_specs(
    specs: Sequence[RunSpec],
    *,
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
    desc: str = "runs",
) -> list[dict[str, Any]]:
    """Run (resume, or read back) every run of ``specs``; returns, in the order of ``specs``,
    each run's ``{"row": runs.csv row, "history": [...]}``.

    ``workers`` > 1 runs that many at once in local processes; ``ray_address`` runs each as a
    Ray task instead (``"local"``: a local instance on 127.0.0.1 with ``workers`` CPUs; on a
    running cluster, as many at once as it has CPUs).
    """
    results: dict[int, dict[str, Any]] = {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), desc=desc, unit="run")
    # Closed at once if this loop is interrupted, so that the pool stops its runs now.
    with contextlib.closing(_execute_all(list(specs), workers, ray_address)) as runs:
        for i, result in runs:
            results[i] = result
            if bar is not None:
                row = result["row"]
                bar.set_postfix_str(
                    f"{row['variant']} seed {row['seed']}: "
                    f"{row['pct_within_10cm']:.1f}% within 10 cm",
                    refresh=False,
                )
                bar.update(1)
    if bar is not None:
        bar.close()
    return [results[i] for i in range(len(specs))]


def _execute_all(
    specs: list[RunSpec], workers: int, ray_address: str | None
) -> Generator[tuple[int, dict[str, Any]], None, None]:
    if ray_address is not None:
        yield from _execute_ray(specs, workers, ray_address)
    elif workers == 1 or len(specs) <= 1:
        for i, spec in enumerate(specs):
            yield i, _execute(spec)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            min(workers, len(specs)),
            mp_context=ctx,
            initializer=_init_run_worker,
            initargs=(os.getpid(),),
        ) as pool:
            futures = {pool.submit(_execute, spec): i for i, spec in enumerate(specs)}
            try:
                for future in as_completed(futures):
                    yield futures[future], future.result()
            except BaseException:
                # Leaving the pool waits for the runs under way: interrupt them, so that each
                # writes its checkpoint at once instead of running to its end (a SIGTERM
                # reaches this process only; a Ctrl-C reaches the workers too). The runs not
                # yet started are dropped; an interrupted worker starts none of them.
                workers_now = list(getattr(pool, "_processes", None) or {})
                pool.shutdown(wait=False, cancel_futures=True)
                _interrupt_workers(workers_now)
                raise


#: Set in a sweep worker by its first interrupt: it then starts no further run.
_WORKER_INTERRUPTED = False


def _on_worker_interrupt(signum: int, frame: Any) -> None:
    global _WORKER_INTERRUPTED
    _WORKER_INTERRUPTED = True
    raise KeyboardInterrupt


def _init_run_worker(parent_pid: int) -> None:
    """A sweep worker: it ends with its parent, and an interrupt (SIGINT) stops its run with a
    checkpoint even where SIGINT was ignored when the sweep started (a shell's background job),
    and keeps it from starting another (:func:`_execute`)."""
    from oscar_kit.rollout.parallel import die_with_parent

    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, _on_worker_interrupt)


def _interrupt_workers(pids: list[int]) -> None:
    """Send SIGINT to the worker processes ``pids`` (of a ``ProcessPoolExecutor``)."""
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGINT)


def _execute_ray(
    specs: list[RunSpec], workers: int, address: str
) -> Generator[tuple[int, dict[str, Any]], None, None]:
    from oscar_kit.rollout.parallel import start_ray

    ray, started_here = start_ray(workers, address)
    try:
        task = ray.remote(num_cpus=1)(_execute)
        # No more runs are on the cluster at once than it has CPUs for (``workers`` on a local
        # instance); the rest wait here, so that an interrupt has no queued task to take back
        # (a cancel can lose the race with a task the cluster is handing to a worker).
        window = workers if started_here else int(ray.cluster_resources().get("CPU", workers))
        window = max(window, 1)
        queue = list(enumerate(specs))[::-1]
        pending: dict[Any, int] = {}

        def submit() -> None:
            while queue and len(pending) < window:
                i, spec = queue.pop()
                pending[task.remote(spec)] = i

        try:
            submit()
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    i = pending.pop(ref)
                    yield i, ray.get(ref)
                # Only once the caller asks for the next run: an interrupt at the yield then
                # has no run to take back that was sent a moment before.
                submit()
        except BaseException:
            # A cluster this sweep did not start outlives it: leave nothing running there.
            # The runs under way get a KeyboardInterrupt and write their checkpoints, as in a
            # local worker; the runs not yet sent are dropped.
            # One cancel each: a second one would interrupt the run again while it writes its
            # checkpoint (and can abort Ray's worker).
            for ref in pending:
                ray.cancel(ref)
            raise
    finally:
        if started_here:
            ray.shutdown()


def summarize_runs(
    rows: Sequence[Mapping[str, Any]], variants: Sequence[str]
) -> list[dict[str, Any]]:
    """Per variant: the number of seeds and the mean and sample standard deviation of each of
    :data:`SUMMARY_COLUMNS` (std 0 for one seed)."""
    out = []
    for name in variants:
        mine = [r for r in rows if r["variant"] == name]
        summary: dict[str, Any] = {"variant": name, "n_seeds": len(mine)}
        for column in SUMMARY_COLUMNS:
            values = np.array([float(r[column]) for r in mine])
            summary[f"{column}_mean"] = float(values.mean()) if len(values) else math.nan
            summary[f"{column}_std"] = float(values.std(ddof=1)) if len(values) > 1 else 0.0
        out.append(summary)
    return out


def write_comparison_figure(
    path: Path, results: Sequence[Mapping[str, Any]], variants: Sequence[str]
) -> Path:
    """Best-so-far mean test distance per generation (mean ± std over seeds) per variant, and
    the final protocol's % within 10 cm and % collisions (mean ± std)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bars) = plt.subplots(1, 2, figsize=(12, 4.5), width_ratios=(3, 2))
    x = np.arange(len(variants))
    within, within_sd, hits, hits_sd = [], [], [], []
    for name in variants:
        mine = [r for r in results if r["row"]["variant"] == name]
        n = min(len(r["history"]) for r in mine)
        curves = np.array(
            [[h["best_so_far_mean_distance_cm"] for h in r["history"][:n]] for r in mine]
        )
        mean, sd = curves.mean(axis=0), curves.std(axis=0)
        (line,) = ax.plot(np.arange(n), mean, label=f"{name} (n={len(mine)})")
        ax.fill_between(np.arange(n), mean - sd, mean + sd, color=line.get_color(), alpha=0.15)
        w = np.array([float(r["row"]["pct_within_10cm"]) for r in mine])
        c = np.array([float(r["row"]["pct_collision"]) for r in mine])
        within.append(w.mean())
        within_sd.append(w.std())
        hits.append(c.mean())
        hits_sd.append(c.std())
    ax.axhline(10.0, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("generation")
    ax.set_ylabel("best-so-far mean test distance [cm]")
    ax.set_title("evolution (mean ± std over seeds)")
    ax.legend(fontsize=8)
    bars.bar(x - 0.2, within, 0.4, yerr=within_sd, label="% within 10 cm", capsize=3)
    bars.bar(x + 0.2, hits, 0.4, yerr=hits_sd, label="% collisions", capsize=3)
    bars.set_xticks(x, variants, rotation=30, ha="right", fontsize=8)
    bars.set_ylim(0, 100)
    bars.set_title("final protocol (mean ± std)")
    bars.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-4"``, ``"0,3,7"`` or a mix (``"0-2,9"``).

    Raises:
        InvalidArgument: Not of that form, or a negative seed.
    """
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part[1:]:
                lo, hi = part.split("-", 1)
                seeds.extend(range(int(lo), int(hi) + 1))
            else:
                seeds.append(int(part))
    except ValueError as exc:
        raise InvalidArgument(
            f"seeds must look like '0-4', '0,3,7' or '0-2,9', got {text!r}"
        ) from exc
    return _check_seeds(seeds)


def _check_seeds(seeds: Iterable[int]) -> list[int]:
    out = []
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise InvalidArgument(f"seeds must be integers >= 0, got {seed!r}")
        out.append(int(seed))
    if not out:
        raise InvalidArgument("a sweep needs at least one seed")
    if len(set(out)) != len(out):
        raise InvalidArgument(f"seeds must be distinct, got {out}")
    return out


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    with tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


__all__ = [
    "RUN_COLUMNS",
    "SUMMARY_COLUMNS",
    "VALIDATION_COLUMNS",
    "RunSpec",
    "Sweep",
    "config_from_dict",
    "merge_settings",
    "parse_seeds",
    "run_specs",
    "summarize_runs",
    "write_comparison_figure",
]
