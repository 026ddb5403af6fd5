"""The ``oscar-kit`` command line.

Every sub-command turns an :class:`~oscar_kit.errors.OscarError` into a one-line message on
stderr and exit code 2 (no traceback). ``--json`` output is one JSON object on stdout.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from oscar_kit.controller import Controller
from oscar_kit.errors import OscarError
from oscar_kit.robot import Oscar6


def _world_readout() -> str:
    """The arm's description and a collision/sensor readout for a few configurations."""
    from oscar_kit.collision import CollisionChecker
    from oscar_kit.robot import Oscar6
    from oscar_kit.scene import paper_scene

    robot = Oscar6()
    scene = paper_scene(2)
    checkers = {m: CollisionChecker(robot, scene, mode=m) for m in ("hand", "full_arm")}
    lines = [robot.describe(), "", f"scene: {scene}"]
    poses_deg = {
        "upright": [0, 0, 0],
        "reaching over the box": [-15, 70, 0],
        "through the box": [-15, 100, 0],
        "hand above the box": [-15, -15, 135],
        "hand near the floor": [-15, -90, -45],
        "forearm on the floor": [90, 110, 60],
    }
    header = (
        f"{'configuration':22s} {'q1..3 [deg]':>16s}  {'hand [m]':>22s}  "
        f"{'hand':>9s}  {'full_arm':>9s}"
    )
    lines += ["", header + "  clearance [m]  sensors [cm] (-x +x -y +y +z -z)"]
    for label, q_deg in poses_deg.items():
        q = robot.full_q(np.radians(q_deg))
        hand = robot.hand_position(q)
        status = {}
        for mode, checker in checkers.items():
            report = checker.check(q)
            status[mode] = "floor" if report.floor else ("HIT" if report else "free")
        full = checkers["full_arm"]
        clearance = full.clearance(q)
        sensors = " ".join(f"{v:4.1f}" for v in full.proximity_cm(q))
        lines.append(
            f"{label:22s} {q_deg!s:>16s}  {np.array2string(hand, precision=3):>22s}  "
            f"{status['hand']:>9s}  {status['full_arm']:>9s}  "
            f"{clearance.distance_m:+.3f} {clearance.body}  {sensors}"
        )
        contacts = full.check(q).contacts
        if contacts:
            lines.append("    contacts: " + ", ".join(f"{c.body}-{c.other}" for c in contacts))
    return "\n".join(lines)


def _cmd_demo(args: argparse.Namespace) -> int:
    from oscar_kit.demo import run_demo

    print(_world_readout())
    print()
    run_demo(args.out, progress=False)
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    print(_world_readout())
    return 0


def _load_controller(args: argparse.Namespace, robot: Oscar6) -> Controller:
    from baselines import make_baseline
    from oscar_kit.network import ControllerNetwork

    if args.controller is not None:
        return ControllerNetwork.load(args.controller)
    return make_baseline(args.baseline, robot)


def _print_report_table(rows: list[tuple[str, str]], title: str) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for label, value in rows:
        table.add_row(label, value)
    Console().print(table)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import json

    from oscar_kit.collision import check_mode
    from oscar_kit.evaluation import evaluate
    from oscar_kit.task import check_joint_limits

    mode = None if args.mode is None else check_mode(args.mode)
    robot = Oscar6()
    controller = _load_controller(args, robot)
    scenes = None
    if args.scenes != "paper":
        from oscar_kit.scene_gen import load_benchmark

        scenes = load_benchmark(args.scenes).test
    report = evaluate(
        controller,
        mode=mode,
        seed=args.seed,
        robot=robot,
        progress=not args.json,
        joint_limits=None if args.joint_limits is None else check_joint_limits(args.joint_limits),
        scenes=scenes,
        sensors=args.sensors,
    )
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        _print_report_table(
            report.table(), f"test protocol: {report.controller}, {report.mode} mode"
        )
    return 0


def _cmd_evolve(args: argparse.Namespace) -> int:
    import json

    from oscar_kit.collision import check_mode
    from oscar_kit.evolution import EvolutionRun, generations_to
    from oscar_kit.recipes import recipe_config
    from oscar_kit.task import check_joint_limits

    settings: dict[str, object] = {
        "stage": args.stage,
        "seed": args.seed,
        "mode": check_mode(args.mode),
        "checkpoint_every": args.checkpoint_every,
        "primary_path": args.primary,
        "workers": args.workers,
        "ray_address": args.ray_address,
    }
    for text in args.set or []:
        _, extra = _parse_variant("set:" + text)
        settings.update(extra)
    if args.generations is not None:
        settings["generations"] = args.generations
    if args.joint_limits is not None:
        settings["joint_limits"] = check_joint_limits(args.joint_limits)
    if args.sensors is not None:
        settings["sensors"] = args.sensors
    if args.scenes is not None:
        settings["scenes"] = args.scenes
    if args.sensor_noise is not None:
        settings["sensor_noise_cm"] = args.sensor_noise
    if args.sensor_dropout is not None:
        settings["sensor_dropout"] = args.sensor_dropout
    from oscar_kit.files import check_output_dir

    if args.primary is not None:
        from oscar_kit.network import ControllerNetwork

        ControllerNetwork.load(args.primary)  # a bad file fails now, before any work
    config = recipe_config(args.recipe, **settings)
    check_output_dir(args.out)
    run = EvolutionRun(config, args.out, progress=not args.json)
    result = run.run(resume=args.resume, overwrite=args.overwrite)
    summary = {
        "out": str(result.out_dir),
        "best_generation": result.best_generation,
        "generations_to_10cm": generations_to(result.history, 10.0),
        "best_test": result.best.metadata.get("test", {}),
        "wall_time_s": result.history[-1]["wall_time_s"],
        "final_report": None if result.final_report is None else result.final_report.to_dict(),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        if result.final_report is not None:
            _print_report_table(
                result.final_report.table(), f"best network (generation {result.best_generation})"
            )
        print(f"wrote {result.out_dir}/best.npz, history.csv, history.json, final_report.json")
    return 0


def _parse_variant(text: str) -> tuple[str, dict[str, object]]:
    """``NAME`` or ``NAME:key=value,key=value`` (values as JSON, else strings; ``params.x``
    sets a SANE parameter)."""
    import json

    from oscar_kit.errors import InvalidArgument

    name, _, body = text.partition(":")
    settings: dict[str, object] = {}
    for item in filter(None, (p.strip() for p in body.split(","))):
        key, eq, raw = item.partition("=")
        if not eq or not key:
            raise InvalidArgument(
                f"--variant {text!r}: settings must be key=value pairs separated by commas"
            )
        try:
            value: object = json.loads(raw)
        except ValueError:
            value = raw
        if key.startswith("params."):
            params = settings.setdefault("params", {})
            if isinstance(params, dict):
                params[key.removeprefix("params.")] = value
        else:
            settings[key] = value
    return name, settings


def _cmd_sweep(args: argparse.Namespace) -> int:
    import json

    from oscar_kit.errors import FileFormatError, InvalidArgument
    from oscar_kit.sweep import Sweep, parse_seeds

    base: dict[str, object] = {}
    variants: dict[str, dict[str, object]] = {}
    if args.grid is not None:
        try:
            grid = json.loads(Path(args.grid).read_text())
        except (OSError, ValueError) as exc:
            raise FileFormatError(f"cannot read grid file {args.grid!r}: {exc}") from exc
        if not isinstance(grid, dict) or not isinstance(grid.get("variants"), dict):
            raise FileFormatError(
                f"grid file {args.grid!r} must be a JSON object with 'variants' (name -> "
                "settings) and optionally 'base' (settings) and 'seeds'"
            )
        base = dict(grid.get("base", {}))
        variants = {str(k): dict(v) for k, v in grid["variants"].items()}
        if args.seeds is None and "seeds" in grid:
            args.seeds = ",".join(str(s) for s in grid["seeds"])
    for text in args.variant or []:
        name, settings = _parse_variant(text)
        variants[name] = settings
    for text in args.set or []:
        _, settings = _parse_variant("base:" + text)
        base.update(settings)
    if not variants:
        raise InvalidArgument("give --grid FILE or at least one --variant NAME[:key=value,...]")
    sweep = Sweep(
        variants,
        parse_seeds(args.seeds or "0-4"),
        args.out,
        base=base,
        workers=args.workers,
        ray_address=args.ray_address,
    )
    rows = sweep.run(progress=not args.json)
    if args.json:
        print(json.dumps({"out": str(sweep.out_dir), "runs": rows}))
    else:
        from oscar_kit.sweep import summarize_runs

        for row in summarize_runs(rows, list(sweep.variants)):
            print(
                f"{row['variant']:>24s}  n={row['n_seeds']}  within 10 cm "
                f"{row['pct_within_10cm_mean']:5.1f} ± {row['pct_within_10cm_std']:4.1f} %  "
                f"collisions {row['pct_collision_mean']:4.1f} ± {row['pct_collision_std']:3.1f} %"
                f"  mean {row['mean_final_distance_cm_mean']:5.1f} cm"
            )
        print(f"wrote {sweep.out_dir}/runs.csv, history.csv, summary.csv, comparison.png")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    import json
    from dataclasses import replace

    from oscar_kit.recipes import get_recipe
    from oscar_kit.reproduce import Plan, reproduce

    plan = Plan.quick() if args.quick else Plan.full()
    if args.recipes is not None:
        names = tuple(r.strip() for r in args.recipes.split(",") if r.strip())
        for name in names:
            get_recipe(name)
        plan = replace(plan, recipes=names)
    if args.modes is not None:
        from oscar_kit.collision import check_mode

        plan = replace(plan, modes=tuple(check_mode(m.strip()) for m in args.modes.split(",")))
    if args.runs is not None:
        if args.runs < 1:
            from oscar_kit.errors import InvalidArgument

            raise InvalidArgument(f"--runs must be a positive integer, got {args.runs}")
        plan = replace(plan, n_runs=args.runs)
    if args.sensors is not None:
        from oscar_kit.world.layout import get_layout

        get_layout(args.sensors)  # an unknown layout fails now, before any work
        plan = replace(plan, overrides={**plan.overrides, "sensors": args.sensors})
    if args.scenes is not None and args.scenes != "paper":
        from oscar_kit.scene_gen import load_benchmark

        load_benchmark(args.scenes)  # an unknown benchmark fails now, before any work
        plan = replace(plan, overrides={**plan.overrides, "scenes": args.scenes})
    results = reproduce(args.out, plan, progress=not args.json, workers=args.workers)
    if args.json:
        print(json.dumps(results))
    else:
        print((Path(args.out) / "report.md").read_text())
        print(f"results, report and figures in {args.out}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    import json

    from oscar_kit.bench.rollout import format_table, run_bench

    report = run_bench(n_trials=args.trials, repeats=args.repeats, mujoco=not args.no_mujoco)
    from oscar_kit.bench.rollout import batch_scaling, one_core, vector_env_rates

    with one_core():
        if args.vector or args.all:
            report["vector_env"] = vector_env_rates()
        if args.scaling or args.all:
            report["scaling"] = batch_scaling()
    if args.evolution or args.all:
        from oscar_kit.bench.rollout import evolution_walls

        report["evolution"] = evolution_walls()
    print(json.dumps(report) if args.json else format_table(report))
    return 0


JOINT_LIMITS_HELP = (
    "saturate: joints stop at their limits and the trial goes on (default); "
    "end: a move past a joint limit ends the trial"
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``oscar-kit``."""
    parser = argparse.ArgumentParser(
        prog="oscar-kit",
        description="OSCAR-6 obstacle avoidance (Moriarty & Miikkulainen 1996) toolkit.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="the main job on the shipped defaults")
    demo.add_argument("--out", default="demo_output", metavar="DIR", help="output folder")
    demo.set_defaults(func=_cmd_demo)
    info = sub.add_parser("info", help="describe the arm and show a collision/sensor readout")
    info.set_defaults(func=_cmd_info)

    ev = sub.add_parser("evaluate", help="run the design §5 test protocol on a controller")
    which = ev.add_mutually_exclusive_group(required=True)
    which.add_argument("--controller", metavar="PATH", help="a saved ControllerNetwork (.npz)")
    which.add_argument(
        "--baseline",
        metavar="NAME",
        help="a baseline controller: dls, joint-path, camera-linear or planner",
    )
    ev.add_argument(
        "--mode",
        default=None,
        help="collision mode: hand (paper) or full_arm (default: the mode a network was "
        "evolved in, else hand)",
    )
    ev.add_argument("--seed", type=int, default=0, help="seed of the start configurations")
    ev.add_argument(
        "--joint-limits",
        default=None,
        metavar="RULE",
        help=JOINT_LIMITS_HELP + " (default: the rule a network was evolved under, else saturate)",
    )
    ev.add_argument(
        "--sensors",
        default=None,
        metavar="LAYOUT",
        help="sensor layout: paper or arm (default: the layout a network was evolved with, "
        "else paper); a network evolved with another layout is refused",
    )
    ev.add_argument(
        "--scenes",
        default="paper",
        metavar="NAME",
        help="paper (the 12 placements) or a generated benchmark (mixed-v1: its held-out "
        "test scenes)",
    )
    ev.add_argument("--json", action="store_true", help="print the report as one JSON object")
    ev.set_defaults(func=_cmd_evaluate)

    from oscar_kit.viz.cli import add_view_parser

    add_view_parser(sub)

    evo = sub.add_parser("evolve", help="evolve primary or secondary networks with SANE")
    evo.add_argument("--stage", choices=("primary", "secondary"), default="primary")
    evo.add_argument("--primary", metavar="PATH", help="fixed primary network (secondary stage)")
    evo.add_argument(
        "--recipe",
        default="default",
        metavar="NAME",
        help="the knobs: default (the toolkit's best) or paper (the paper's own); docs/recipes.md",
    )
    evo.add_argument("--generations", type=int, help="generations (default: the recipe's)")
    evo.add_argument("--seed", type=int, default=0)
    evo.add_argument("--mode", default="hand", help="collision mode: hand (paper) or full_arm")
    evo.add_argument("--out", required=True, metavar="DIR", help="output folder")
    evo.add_argument(
        "--resume",
        action="store_true",
        help="continue from DIR/checkpoint.npz (a finished run goes on into a polish or reflex "
        "added or lengthened with --set)",
    )
    evo.add_argument(
        "--overwrite", action="store_true", help="replace a run that DIR already holds"
    )
    evo.add_argument(
        "--set",
        action="append",
        metavar="k=v,...",
        help="override recipe settings, e.g. params.n_neurons=400,trials_per_network=5",
    )
    evo.add_argument("--checkpoint-every", type=int, default=10, metavar="N")
    evo.add_argument("--workers", type=int, default=1, help="worker processes for rollouts")
    evo.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="run rollouts on Ray: local (start one on 127.0.0.1), auto, or HOST:PORT",
    )
    evo.add_argument("--joint-limits", default="saturate", metavar="RULE", help=JOINT_LIMITS_HELP)
    evo.add_argument(
        "--sensors",
        default=None,
        metavar="LAYOUT",
        help="the networks' sensor layout: paper (6 hand sensors, 9 inputs), arm (also two "
        "rings of 4 on the forearm, 17 inputs), paper_joints (paper and the 3 joint angles, 12 "
        "inputs), paper_direction (the offset capped keeping its direction), ...; "
        "docs/sensor_layouts.md",
    )
    evo.add_argument(
        "--scenes",
        default=None,
        metavar="NAME",
        help="paper (the 12 placements) or a generated benchmark, e.g. mixed-v1 (train on its "
        "training scenes, test on its held-out ones)",
    )
    evo.add_argument("--sensor-noise", type=float, metavar="CM", help="Gaussian noise [cm]")
    evo.add_argument(
        "--sensor-dropout", type=float, metavar="P", help="probability of a missed reading"
    )
    evo.add_argument("--json", action="store_true", help="print a JSON summary only")
    evo.set_defaults(func=_cmd_evolve)

    sw = sub.add_parser("sweep", help="a grid of named evolution settings x seeds, one table")
    sw.add_argument("--grid", metavar="FILE", help="JSON: {base: {...}, variants: {name: {...}}}")
    sw.add_argument(
        "--variant",
        action="append",
        metavar="NAME[:k=v,...]",
        help="a variant, e.g. in01:input_scale=0.1 or small:params.n_neurons=800 (repeatable)",
    )
    sw.add_argument("--set", action="append", metavar="k=v,...", help="base settings")
    sw.add_argument("--seeds", metavar="LIST", help="e.g. 0-4 or 0,3,7 (default 0-4)")
    sw.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder; run again to resume, or with more seeds or variants to grow the grid",
    )
    sw.add_argument("--workers", type=int, default=1, help="runs at once (local processes)")
    sw.add_argument(
        "--ray-address", metavar="ADDR", help="run each run as a Ray task: local, auto, HOST:PORT"
    )
    sw.add_argument("--json", action="store_true", help="print one JSON object")
    sw.set_defaults(func=_cmd_sweep)

    bench = sub.add_parser("bench", help="arm-moves/s: serial, batched, MuJoCo reference")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--trials", type=int, default=200, help="batch size B")
    bench.add_argument("--repeats", type=int, default=5, help="runs; medians are reported")
    bench.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo reference")
    bench.add_argument(
        "--vector", action="store_true", help="also the vector env (N = 1, 64, 1024)"
    )
    bench.add_argument("--scaling", action="store_true", help="also moves/s by batch size")
    bench.add_argument(
        "--evolution", action="store_true", help="also 200-generation runs, 1 and 2 workers"
    )
    bench.add_argument("--all", action="store_true", help="all of the above")
    bench.set_defaults(func=_cmd_bench)

    rep = sub.add_parser("reproduce", help="the paper's experiment: 10 runs per stage, both modes")
    size = rep.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="a reduced version (a few minutes)")
    size.add_argument("--full", action="store_true", help="the full experiment (default)")
    rep.add_argument("--out", default="reproduction", metavar="DIR", help="output folder")
    rep.add_argument("--workers", type=int, default=1, help="runs at once (local processes)")
    rep.add_argument("--recipes", metavar="LIST", help="e.g. paper,default (the default)")
    rep.add_argument("--modes", metavar="LIST", help="e.g. hand,full_arm (the default)")
    rep.add_argument("--runs", type=int, metavar="N", help="runs per recipe, stage and mode")
    rep.add_argument(
        "--sensors", metavar="LAYOUT", help="the networks' sensor layout: paper (default) or arm"
    )
    rep.add_argument(
        "--scenes",
        metavar="NAME",
        help="paper (the 12 placements, default) or a generated benchmark, e.g. mixed-v1 "
        "(runs train on its training scenes; every protocol number is on its held-out ones)",
    )
    rep.add_argument("--json", action="store_true", help="print results.json only")
    rep.set_defaults(func=_cmd_reproduce)
    return parser


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is so that every ``finally`` (worker pools, locks,
    the evolution's checkpoint) runs as for Ctrl-C."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``oscar-kit``; returns the exit code.

    Errors in input: one line on stderr, exit code 2. Ctrl-C: one line, exit code 130; SIGTERM:
    one line, exit code 143 (an evolution writes its checkpoint first in both cases).
    """
    import signal

    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return func(args)
    except OscarError as exc:
        print(f"oscar-kit {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        what = "terminated" if isinstance(exc, _Terminated) else "interrupted"
        where = getattr(args, "out", None)
        tail = (
            f"; finished work is kept in {where!s} (resume with the same command"
            + (" and --resume" if args.command == "evolve" else "")
            + ")"
            if where
            else ""
        )
        print(f"oscar-kit {args.command}: {what}{tail}", file=sys.stderr)
        return 143 if isinstance(exc, _Terminated) else 130
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
