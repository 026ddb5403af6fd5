"""Arm moves per second of the serial loop, the numpy batched rollout, the compiled move and
a MuJoCo reference loop.

Why: evolution's cost is arm moves (~1.5 million per primary run, design §6), so the rollout
back-ends are compared in arm-moves per second on the same trials and networks. One arm move is
the network's forward pass on the observation, the joint update, the legality check, the
collision check (hand sphere, or the whole arm with its sub-steps) and the six sensors.

Engines: ``serial`` (one trial at a time, numpy world), ``batched`` (lock-step, numpy world: the
reference), ``compiled`` (:class:`~oscar_kit.rollout.batched.BatchedBackend` with
``kernel="compiled"``: in hand mode the fused compiled loop of :mod:`oscar_kit.world.compiled`,
each whole trial, network included, in one compiled loop, equal to the numpy path to rounding;
in full-arm mode the lock-step loop with the compiled full-arm move,
:class:`~oscar_kit.world.compiled.ArmKernel`, and each step's sensors, forward passes and
action rule in one compiled call, equal to the numpy path to rounding, every outcome and move
count identical; with ``fused=False`` numpy's forward pass, equal bit for bit) and ``mujoco``.

The workload: ``n_trials`` trials in paper placement 2 (training targets valid there, seeded
starts, :func:`~oscar_kit.bench.workloads.single_scene_batch`), the box MuJoCo's model gets,
with :func:`~oscar_kit.bench.workloads.moving_networks`, which move until they hit a limit,
the floor, the box or 40 moves. The serial loop runs the first ``serial_trials`` of them (it is
slow; the rate is per move). Every engine runs once to warm up, then ``repeats`` times,
interleaved, on one CPU core; each rate is moves per second of the process's CPU time (so
that other work on a shared machine does not count), the median over the repeats; the wall-clock
rates are reported too.

Run ``python -m oscar_kit.bench.rollout [--json]`` or ``python benchmarks/bench_rollout.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, nullcontext
from functools import partial
from typing import Any

import numpy as np

from oscar_kit.bench.workloads import moving_networks, single_scene_batch
from oscar_kit.collision import MODES, Mode, check_mode
from oscar_kit.errors import DependencyNotInstalled, InvalidArgument
from oscar_kit.robot import Oscar6
from oscar_kit.rollout.base import BatchResult
from oscar_kit.rollout.batched import BatchedBackend
from oscar_kit.rollout.serial import SerialBackend

#: The placement of the benchmark's box (the MuJoCo model's box).
BENCH_PLACEMENT = 2
#: Speed targets of issue 5 (ratios of arm-moves per second).
TARGETS = {
    "hand": {
        "batched_over_serial": 10.0,
        "batched_over_mujoco": 5.0,
        "compiled_moves_per_s": 1_000_000.0,
        "compiled_over_batched": 4.0,
        "compiled_over_mujoco": 20.0,
    },
    "full_arm": {"batched_over_mujoco": 5.0, "compiled_over_mujoco": 5.0},
}


@contextmanager
def one_core() -> Iterator[int | None]:
    """Pin the process to one CPU core while benchmarking (Linux); yields the core or None."""
    getter = getattr(os, "sched_getaffinity", None)
    setter = getattr(os, "sched_setaffinity", None)
    if getter is None or setter is None:
        yield None
        return
    before = getter(0)
    core = min(before)
    setter(0, {core})
    try:
        yield core
    finally:
        setter(0, before)


def _rate(run: Callable[[], BatchResult]) -> tuple[float, float, BatchResult]:
    """Moves per second of CPU time and of wall time, and the result, of one run."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = run()
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    moves = float(result.moves.sum())
    return moves / cpu, moves / wall, result


def run_bench(
    *,
    n_trials: int = 200,
    serial_trials: int = 40,
    repeats: int = 5,
    seed: int = 0,
    modes: Sequence[str] = MODES,
    mujoco: bool = True,
    pin_cpu: bool = True,
) -> dict[str, Any]:
    """Measure arm-moves per second per engine and mode; returns JSON-serialisable data.

    Args:
        n_trials: Trials of the batched and MuJoCo runs (the batch size B).
        serial_trials: Trials of the serial run (the first of the same trials).
        repeats: Timed runs per engine; rates are medians.
        seed: Seed of the starts and networks.
        modes: Collision modes to measure.
        mujoco: Also time the MuJoCo reference loop (needs ``pip install mujoco``; reported as
            ``null`` with the reason when it is missing).
        pin_cpu: Run on one CPU core.

    Raises:
        InvalidArgument: Non-positive sizes or unknown modes.
    """
    for label, value in (
        ("n_trials", n_trials),
        ("serial_trials", serial_trials),
        ("repeats", repeats),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InvalidArgument(f"{label} must be a positive integer, got {value!r}")
    checked: list[Mode] = [check_mode(m) for m in modes]
    robot = Oscar6()
    trials = single_scene_batch(robot, n_trials, placement=BENCH_PLACEMENT, seed=seed)
    w_in, w_out = moving_networks(np.random.default_rng(seed), n_trials)
    serial_subset = trials.take(slice(0, min(serial_trials, n_trials)))
    k = len(serial_subset)
    serial = SerialBackend(robot, kernel="numpy")
    batched = BatchedBackend(robot, kernel="numpy")
    compiled: BatchedBackend | None = None
    out_note: str | None = None
    try:
        compiled = BatchedBackend(robot, kernel="compiled")
        for mode in checked:
            compiled.world.kernel(mode)
    except DependencyNotInstalled as exc:
        compiled, out_note = None, str(exc)
    mujoco_note: str | None = None
    out: dict[str, Any] = {
        "unit": "arm_moves_per_s",
        "batch_size": n_trials,
        "serial_trials": k,
        "repeats": repeats,
        "seed": seed,
        "placement": BENCH_PLACEMENT,
        "networks": "moving_networks (SANE-initial genes + reaching bias)",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "modes": {},
        "compiled_note": out_note,
    }
    with one_core() if pin_cpu else nullcontext(None) as core:
        out["cpu_core"] = core
        for mode in checked:
            engines: dict[str, Callable[[], BatchResult]] = {
                "serial": partial(
                    serial.run, w_in[:k], w_out[:k], serial_subset, mode=mode, step_limit_deg=5.0
                ),
                "batched": partial(batched.run, w_in, w_out, trials, mode=mode, step_limit_deg=5.0),
            }
            if compiled is not None:
                engines["compiled"] = partial(
                    compiled.run, w_in, w_out, trials, mode=mode, step_limit_deg=5.0
                )
            if mujoco and mujoco_note is None:
                try:
                    from oscar_kit.bench.mujoco_reference import MujocoReference

                    reference = MujocoReference(robot, mode=mode)
                    engines["mujoco"] = partial(reference.run, w_in, w_out, trials)
                except DependencyNotInstalled as exc:
                    mujoco_note = str(exc)
            rates: dict[str, list[float]] = {name: [] for name in engines}
            walls: dict[str, list[float]] = {name: [] for name in engines}
            results: dict[str, BatchResult] = {}
            for name, engine in engines.items():
                _, _, results[name] = _rate(engine)  # warm-up (caches, imports)
            for _ in range(repeats):
                for name, engine in engines.items():
                    rate, wall, _ = _rate(engine)
                    rates[name].append(rate)
                    walls[name].append(wall)
            med = {name: statistics.median(v) for name, v in rates.items()}
            entry: dict[str, Any] = {
                "moves_per_s": med,
                "runs_moves_per_s": rates,
                "wall_moves_per_s": {name: statistics.median(v) for name, v in walls.items()},
                "moves_per_run": {n: int(r.moves.sum()) for n, r in results.items()},
                "outcomes": {n: r.counts() for n, r in results.items()},
                "batched_equals_serial": bool(
                    np.array_equal(results["batched"].outcome[:k], results["serial"].outcome)
                    and np.array_equal(results["batched"].score[:k], results["serial"].score)
                ),
                "batched_over_serial": med["batched"] / med["serial"],
            }
            if "compiled" in med:
                entry["compiled_moves_per_s"] = med["compiled"]
                entry["compiled_over_batched"] = med["compiled"] / med["batched"]
                fused, ref = results["compiled"], results["batched"]
                # The stated tolerance (the fused loop's, oscar_kit.rollout.batched; the
                # full-arm move is bit-exact, within it): every outcome and move count,
                # configurations to 1e-9 rad.
                entry["compiled_equals_batched"] = bool(
                    np.array_equal(fused.outcome, ref.outcome)
                    and np.array_equal(fused.moves, ref.moves)
                    and np.max(np.abs(fused.final_q - ref.final_q), initial=0.0) <= 1e-9
                )
                entry["compiled_max_q_difference_rad"] = float(
                    np.max(np.abs(fused.final_q - ref.final_q), initial=0.0)
                )
                entry["compiled_identical_to_batched"] = all(
                    np.array_equal(getattr(fused, f), getattr(ref, f))
                    for f in ("outcome", "moves", "final_q", "score", "final_distance_cm")
                )
            if "mujoco" in med:
                entry["batched_over_mujoco"] = med["batched"] / med["mujoco"]
                if "compiled" in med:
                    entry["compiled_over_mujoco"] = med["compiled"] / med["mujoco"]
                entry["mujoco_outcome_agreement"] = float(
                    np.mean(results["mujoco"].outcome == results["batched"].outcome)
                )
            entry["targets"] = {
                name: {"target": t, "met": bool(entry.get(name, 0.0) >= t)}
                for name, t in TARGETS[mode].items()
                if name in entry
            }
            out["modes"][mode] = entry
    out["mujoco"] = None if mujoco_note else ("skipped" if not mujoco else "measured")
    if mujoco_note:
        out["mujoco_note"] = mujoco_note
    return out


def vector_env_rates(
    sizes: Sequence[int] = (1, 64, 1024), steps: int = 60, seed: int = 0
) -> dict[str, Any]:
    """Env steps per CPU-second of the native vector env and of ``SyncVectorEnv`` per N.

    Both run the same random actions (moving, never stopping) from the same seed, with
    autoreset; the first step is not timed.
    """
    import gymnasium as gym

    import oscar_kit.env  # noqa: F401  (registers OscarReach-v0)

    out: dict[str, Any] = {"steps_per_s": {}, "steps": steps}
    for n in sizes:
        rng = np.random.default_rng(seed)
        actions = rng.uniform(-1.0, 1.0, size=(steps + 1, n, 7)).astype(np.float32)
        actions[..., 1:6:2] = np.abs(actions[..., 1:6:2])
        actions[..., 6] = -1.0
        row: dict[str, float] = {}
        for label, mode in (("native", "vector_entry_point"), ("sync", "sync")):
            env = gym.make_vec("OscarReach-v0", num_envs=n, vectorization_mode=mode)
            env.reset(seed=seed)
            env.step(actions[0])
            cpu = time.process_time()
            for k in range(1, steps + 1):
                env.step(actions[k])
            row[label] = steps * n / (time.process_time() - cpu)
            env.close()
        row["native_over_sync"] = row["native"] / row["sync"]
        out["steps_per_s"][str(n)] = row
    return out


def batch_scaling(
    sizes: Sequence[int] = (1, 8, 64, 512, 4096), seed: int = 0, repeats: int = 3
) -> dict[str, Any]:
    """Hand-mode arm-moves per CPU-second of the numpy and the compiled lock-step per batch
    size B (same trials and networks per B; medians of ``repeats`` runs)."""
    robot = Oscar6()
    engines: dict[str, BatchedBackend] = {"batched": BatchedBackend(robot, kernel="numpy")}
    try:
        compiled = BatchedBackend(robot, kernel="compiled", chunk_size=max(sizes))
        compiled.world.kernel("hand")
        engines["compiled"] = compiled
    except DependencyNotInstalled:
        pass
    engines["batched"].chunk_size = max(sizes)
    out: dict[str, Any] = {"moves_per_s": {}}
    for b in sizes:
        trials = single_scene_batch(robot, b, placement=BENCH_PLACEMENT, seed=seed)
        w_in, w_out = moving_networks(np.random.default_rng(seed), b)
        row = {}
        for name, backend in engines.items():
            run = partial(backend.run, w_in, w_out, trials, mode="hand")
            run()
            row[name] = statistics.median(_rate(run)[0] for _ in range(repeats))
        out["moves_per_s"][str(b)] = row
    return out


def evolution_walls(
    modes: Sequence[str] = MODES, workers: Sequence[int] = (1, 2), generations: int = 200
) -> dict[str, Any]:
    """Wall time [s] of one paper primary run (``generations``, seed 2, no final protocol) per
    mode and number of rollout workers; the run's history is the same for every count."""
    import tempfile

    from oscar_kit.evolution import EvolutionConfig, EvolutionRun

    out: dict[str, Any] = {"generations": generations, "wall_s": {}}
    for mode in modes:
        row = {}
        for w in workers:
            config = EvolutionConfig(
                generations=generations,
                seed=2,
                mode=check_mode(mode),
                workers=w,
                final_protocol=False,
                checkpoint_every=generations,
            )
            with tempfile.TemporaryDirectory() as tmp:
                started = time.perf_counter()
                EvolutionRun(config, f"{tmp}/run", progress=False).run()
                row[str(w)] = time.perf_counter() - started
        out["wall_s"][mode] = row
    return out


def format_table(report: dict[str, Any]) -> str:
    """A plain-text table of :func:`run_bench`'s report."""
    lines = [
        f"arm-moves per CPU-second, median of {report['repeats']} runs on one core "
        f"(B = {report['batch_size']}, serial on {report['serial_trials']} trials)",
        f"{'mode':9s} {'serial':>10s} {'batched':>10s} {'compiled':>10s} {'mujoco':>10s} "
        f"{'bat/ser':>8s} {'bat/mj':>8s} {'cmp/bat':>8s} {'cmp/mj':>8s}",
    ]

    def cell(value: float | None, width: int, digits: int) -> str:
        return f"{'-':>{width}s}" if value is None else f"{value:{width}.{digits}f}"

    for mode, e in report["modes"].items():
        r = e["moves_per_s"]
        lines.append(
            f"{mode:9s} {r['serial']:10.0f} {r['batched']:10.0f} "
            f"{cell(r.get('compiled'), 10, 0)} {cell(r.get('mujoco'), 10, 0)} "
            f"{e['batched_over_serial']:8.2f} {cell(e.get('batched_over_mujoco'), 8, 2)} "
            f"{cell(e.get('compiled_over_batched'), 8, 2)} "
            f"{cell(e.get('compiled_over_mujoco'), 8, 2)}"
        )
    if report.get("mujoco_note"):
        lines.append(f"MuJoCo not measured: {report['mujoco_note']}")
    if report.get("compiled_note"):
        lines.append(f"compiled move not measured: {report['compiled_note']}")
    if "vector_env" in report:
        lines.append("vector env, env steps per CPU-second:")
        for n, row in report["vector_env"]["steps_per_s"].items():
            lines.append(
                f"  N = {n:>5s}: native {row['native']:10.0f}   SyncVectorEnv {row['sync']:10.0f}"
                f"   ratio {row['native_over_sync']:6.1f}"
            )
    if "scaling" in report:
        lines.append("hand mode, arm-moves per CPU-second by batch size:")
        for b, row in report["scaling"]["moves_per_s"].items():
            cells = "   ".join(f"{k} {v:10.0f}" for k, v in row.items())
            lines.append(f"  B = {b:>5s}: {cells}")
    if "evolution" in report:
        ev = report["evolution"]
        lines.append(f"one {ev['generations']}-generation paper primary run, wall [s]:")
        for mode, row in ev["wall_s"].items():
            cells = "   ".join(f"{w} worker(s) {t:6.1f}" for w, t in row.items())
            lines.append(f"  {mode:9s}: {cells}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; ``--json`` prints one JSON object and nothing else."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--trials", type=int, default=200, help="batch size B")
    parser.add_argument("--serial-trials", type=int, default=40, help="trials of the serial run")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs; medians reported")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--mode", choices=[*MODES, "both"], default="both")
    parser.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo reference")
    args = parser.parse_args(argv)
    report = run_bench(
        n_trials=args.trials,
        serial_trials=args.serial_trials,
        repeats=args.repeats,
        seed=args.seed,
        modes=MODES if args.mode == "both" else (args.mode,),
        mujoco=not args.no_mujoco,
    )
    print(json.dumps(report) if args.json else format_table(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["BENCH_PLACEMENT", "TARGETS", "format_table", "main", "one_core", "run_bench"]
