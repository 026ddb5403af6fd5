"""Seeded scenes beyond the paper's twelve boxes: several obstacles of random kind, size and pose.

The paper (§6) names "less regular obstacles" as its next step. :func:`generate_scene` draws a
scene of ``min_obstacles..max_obstacles`` obstacles from a :class:`SceneSpec`: oriented boxes of
random extents, cylinders, spheres and convex meshes (the hull of random points), each centred
at a random azimuth within the reach sector, distance from the base axis and height. A scene is
kept only if it has the paper scenes' validity: the arm's neutral configuration is free, at
least ``min_valid_targets`` of the 50 test targets keep the obstacle margin (hand radius + 2 cm)
from every obstacle, and a legal start can be drawn. Every draw comes from the generator given,
so the same seed gives the same scenes.

:data:`BENCHMARKS` names benchmarks of such scenes (a train and a held-out test split). They ship
as data (``oscar_kit/data/scenes_<name>.json``, loaded by :func:`load_benchmark`) and
``tests/test_scene_gen.py`` regenerates them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import trimesh

from oscar_kit.collision import CollisionChecker
from oscar_kit.errors import FileFormatError, InvalidArgument, UnknownName, check_seed
from oscar_kit.robot import Oscar6
from oscar_kit.scene import Obstacle, Scene
from oscar_kit.targets import paper_targets
from oscar_kit.task import ReachTask

FloatArray = npt.NDArray[np.float64]

#: The obstacle kinds a scene can hold.
KINDS = ("box", "cylinder", "sphere", "mesh")
#: Start and target keep this distance from every obstacle: hand radius + 2 cm [m].
MARGIN_M = 0.07


@dataclass(frozen=True)
class SceneSpec:
    """What :func:`generate_scene` draws.

    Attributes:
        min_obstacles: Fewest obstacles per scene.
        max_obstacles: Most obstacles per scene.
        kinds: Obstacle kinds to draw from (:data:`KINDS`), uniformly.
        size_m: Range of an obstacle's size [m]: box edges, cylinder and sphere diameters and
            lengths, the extent of a mesh's points.
        distance_m: Range of an obstacle centre's distance from the base axis [m].
        height_m: Range of an obstacle centre's height [m].
        max_azimuth_deg: Obstacle centres lie within this azimuth of world +x [deg] (the reach
            sector of the targets is ±90°).
        min_valid_targets: Fewest of the 50 test targets that must keep the obstacle margin.
    """

    min_obstacles: int = 2
    max_obstacles: int = 4
    kinds: tuple[str, ...] = KINDS
    size_m: tuple[float, float] = (0.10, 0.30)
    distance_m: tuple[float, float] = (0.45, 0.95)
    height_m: tuple[float, float] = (0.15, 0.95)
    max_azimuth_deg: float = 90.0
    min_valid_targets: int = 30

    def __post_init__(self) -> None:
        if not 1 <= self.min_obstacles <= self.max_obstacles:
            raise InvalidArgument(
                f"need 1 <= min_obstacles <= max_obstacles, got {self.min_obstacles}, "
                f"{self.max_obstacles}"
            )
        unknown = set(self.kinds) - set(KINDS)
        if not self.kinds or unknown:
            raise UnknownName("obstacle kind", sorted(unknown)[0] if unknown else "", KINDS)
        for label, (lo, hi) in (
            ("size_m", self.size_m),
            ("distance_m", self.distance_m),
            ("height_m", self.height_m),
        ):
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
                raise InvalidArgument(f"{label} must be a range 0 < low <= high [m], got {lo, hi}")
        if not 0 <= self.min_valid_targets <= 50:
            raise InvalidArgument(
                f"min_valid_targets must be in 0..50, got {self.min_valid_targets}"
            )


def _rotation(rng: np.random.Generator) -> FloatArray:
    """A uniformly random rotation matrix (from a random unit quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return np.asarray(trimesh.transformations.quaternion_matrix(q)[:3, :3])


def random_obstacle(rng: np.random.Generator, spec: SceneSpec, name: str) -> trimesh.Trimesh:
    """One obstacle as a watertight mesh in the world frame [m]."""
    kind = spec.kinds[int(rng.integers(len(spec.kinds)))]
    lo, hi = spec.size_m
    if kind == "box":
        mesh = trimesh.creation.box(extents=rng.uniform(lo, hi, size=3))
    elif kind == "cylinder":
        mesh = trimesh.creation.cylinder(
            radius=0.5 * rng.uniform(lo, hi), height=rng.uniform(lo, hi), sections=24
        )
    elif kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.5 * rng.uniform(lo, hi))
    else:
        points = rng.uniform(-0.5, 0.5, size=(16, 3)) * rng.uniform(lo, hi, size=3)
        mesh = trimesh.convex.convex_hull(points)
    pose = np.eye(4)
    pose[:3, :3] = _rotation(rng)
    azimuth = math.radians(rng.uniform(-spec.max_azimuth_deg, spec.max_azimuth_deg))
    distance = rng.uniform(*spec.distance_m)
    pose[:2, 3] = [distance * math.cos(azimuth), distance * math.sin(azimuth)]
    pose[2, 3] = rng.uniform(*spec.height_m)
    mesh.apply_transform(pose)
    mesh.metadata["name"] = name
    mesh.metadata["kind"] = kind
    return mesh


def valid_scene(scene: Scene, robot: Oscar6, spec: SceneSpec, rng: np.random.Generator) -> bool:
    """Whether ``scene`` has the paper scenes' validity (see the module docstring)."""
    checker = CollisionChecker(robot, scene, mode="full_arm")
    if checker.in_collision(robot.neutral()):
        return False
    test = paper_targets().test
    margin = np.array([scene.obstacle_distance(t) >= MARGIN_M for t in test])
    if int(margin.sum()) < spec.min_valid_targets:
        return False
    try:
        ReachTask(robot, scene, mode="full_arm").sample_start(rng, max_tries=2000)
    except InvalidArgument:
        return False
    return True


def generate_scene(
    rng: np.random.Generator,
    spec: SceneSpec | None = None,
    *,
    name: str = "generated",
    robot: Oscar6 | None = None,
    max_tries: int = 200,
) -> Scene:
    """A random valid scene (drawn again until valid, at most ``max_tries`` times).

    Raises:
        InvalidArgument: No valid scene in ``max_tries`` draws (the spec asks too much).
    """
    spec = SceneSpec() if spec is None else spec
    robot = Oscar6() if robot is None else robot
    for _ in range(max_tries):
        n = int(rng.integers(spec.min_obstacles, spec.max_obstacles + 1))
        meshes = [random_obstacle(rng, spec, f"{name}_obstacle{i}") for i in range(n)]
        scene = Scene(
            [Obstacle.from_mesh(m, m.metadata["name"]) for m in meshes], floor=True, name=name
        )
        if valid_scene(scene, robot, spec, rng):
            return scene
    raise InvalidArgument(f"no valid scene in {max_tries} draws of {spec}")


@dataclass(frozen=True)
class Benchmark:
    """A named benchmark of generated scenes: ``train`` for learning, ``test`` held out."""

    name: str
    train: tuple[Scene, ...]
    test: tuple[Scene, ...]
    spec: SceneSpec = field(default_factory=SceneSpec)
    seed: int = 0


#: Named benchmarks: their generator settings (seed, split sizes, spec).
BENCHMARKS: dict[str, dict[str, Any]] = {
    "mixed-v1": {"seed": 2026, "n_train": 16, "n_test": 8, "spec": SceneSpec()},
}


def generate_benchmark(name: str, robot: Oscar6 | None = None) -> Benchmark:
    """Generate the named benchmark from its settings (what the shipped data file holds)."""
    if name not in BENCHMARKS:
        raise UnknownName("scene benchmark", name, sorted(BENCHMARKS))
    cfg = BENCHMARKS[name]
    seed = check_seed(cfg["seed"])
    robot = Oscar6() if robot is None else robot
    scenes = []
    for i in range(cfg["n_train"] + cfg["n_test"]):
        split = "train" if i < cfg["n_train"] else "test"
        rng = np.random.default_rng([seed, i])
        scenes.append(generate_scene(rng, cfg["spec"], name=f"{name}/{split}{i}", robot=robot))
    n = cfg["n_train"]
    return Benchmark(name, tuple(scenes[:n]), tuple(scenes[n:]), cfg["spec"], seed)


def _scene_to_json(scene: Scene) -> dict[str, Any]:
    return {
        "name": scene.name,
        "floor": scene.floor,
        "obstacles": [
            {
                "name": o.name,
                "vertices": np.asarray(o.mesh.vertices).tolist(),
                "faces": np.asarray(o.mesh.faces).tolist(),
            }
            for o in scene.obstacles
        ],
    }


def save_benchmark(benchmark: Benchmark, path: str | Path) -> Path:
    """Write a benchmark's scenes as JSON (vertices [m] and faces of every obstacle)."""
    from oscar_kit.files import atomic_write_text

    path = Path(path)
    data = {
        "format": "oscar_kit.SceneBenchmark",
        "version": 1,
        "name": benchmark.name,
        "seed": benchmark.seed,
        "train": [_scene_to_json(s) for s in benchmark.train],
        "test": [_scene_to_json(s) for s in benchmark.test],
    }
    atomic_write_text(path, json.dumps(data))
    return path


def _scene_from_json(data: dict[str, Any]) -> Scene:
    obstacles = [
        Obstacle.from_mesh(
            trimesh.Trimesh(np.asarray(o["vertices"]), np.asarray(o["faces"]), process=False),
            o["name"],
        )
        for o in data["obstacles"]
    ]
    return Scene(obstacles, floor=bool(data["floor"]), name=data["name"])


#: The shipped benchmarks loaded so far, by name (building their solids takes seconds).
_SHIPPED: dict[str, Benchmark] = {}


def load_benchmark(name: str, path: str | Path | None = None) -> Benchmark:
    """The named benchmark as shipped (or from ``path``).

    A shipped benchmark is read once per process and then shared: treat its scenes and
    meshes as read-only.

    Raises:
        UnknownName: No such benchmark.
        FileFormatError: The file is missing or is not a saved benchmark.
    """
    if path is None:
        if name not in BENCHMARKS:
            raise UnknownName("scene benchmark", name, sorted(BENCHMARKS))
        if name not in _SHIPPED:
            source = resources.files("oscar_kit") / "data" / f"scenes_{name}.json"
            _SHIPPED[name] = _parse_benchmark(name, source.read_text())
        return _SHIPPED[name]
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise FileFormatError(f"cannot read scene benchmark {str(path)!r}: {exc}") from exc
    return _parse_benchmark(name, text)


def _parse_benchmark(name: str, text: str) -> Benchmark:
    try:
        data = json.loads(text)
        if data.get("format") != "oscar_kit.SceneBenchmark" or data.get("version") != 1:
            raise FileFormatError(f"{name!r} is not a saved scene benchmark (version 1)")
        cfg = BENCHMARKS.get(data["name"], {})
        return Benchmark(
            data["name"],
            tuple(_scene_from_json(s) for s in data["train"]),
            tuple(_scene_from_json(s) for s in data["test"]),
            cfg.get("spec", SceneSpec()),
            int(data["seed"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise FileFormatError(f"scene benchmark {name!r} is malformed: {exc!r}") from exc


__all__ = [
    "BENCHMARKS",
    "KINDS",
    "MARGIN_M",
    "Benchmark",
    "SceneSpec",
    "generate_benchmark",
    "generate_scene",
    "load_benchmark",
    "random_obstacle",
    "save_benchmark",
    "valid_scene",
]
