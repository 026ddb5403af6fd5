"""The public API: every name in ``__all__`` exists (star-import), and the design §9 names."""

from __future__ import annotations

import importlib

import pytest

MODULES = [
    "oscar_kit",
    "oscar_kit.errors",
    "oscar_kit.robot",
    "oscar_kit.scene",
    "oscar_kit.collision",
    "oscar_kit.sensors",
    "oscar_kit.controller",
    "oscar_kit.network",
    "oscar_kit.targets",
    "oscar_kit.task",
    "oscar_kit.ik",
    "oscar_kit.evaluation",
    "oscar_kit.env",
    "oscar_kit.sane",
    "oscar_kit.evolution",
    "oscar_kit.rollout",
    "oscar_kit.viz",
    "oscar_kit.pretrained",
    "oscar_kit.reproduce",
    "oscar_kit.demo",
    "oscar_kit.budget",
    "oscar_kit.sweep",
    "oscar_kit.recipes",
    "oscar_kit.cartpole",
    "oscar_kit.files",
    "baselines",
]


@pytest.mark.parametrize("name", MODULES)
def test_star_import_matches_all(name: str) -> None:
    module = importlib.import_module(name)
    namespace: dict[str, object] = {}
    exec(f"from {name} import *", namespace)
    exported = {k for k in namespace if k != "__builtins__"}
    assert exported == set(module.__all__)
    assert len(module.__all__) == len(set(module.__all__))


def test_every_error_derives_from_oscar_error() -> None:
    from oscar_kit import errors

    for name in errors.__all__:
        obj = getattr(errors, name)
        if isinstance(obj, type):
            assert issubclass(obj, errors.OscarError)


def test_package_ships_its_type_information() -> None:
    from importlib import resources

    assert resources.files("oscar_kit").joinpath("py.typed").is_file()
