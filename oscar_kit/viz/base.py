"""The interface every oscar_kit viewer implements (after Pinocchio's ``BaseVisualizer``).

A viewer draws one robot in one scene: :meth:`BaseViewer.display` shows a configuration,
:meth:`BaseViewer.play` animates one or more episodes of the same trial together,
:meth:`BaseViewer.save_html` writes a page that plays the animation with no server, and
:meth:`BaseViewer.close` releases everything the viewer started (it is also a context manager).
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy.typing as npt

from oscar_kit.robot import Oscar6
from oscar_kit.scene import Scene
from oscar_kit.task import Episode


class BaseViewer(abc.ABC):
    """A viewer of one robot in one scene.

    Args:
        robot: The arm to draw (the default OSCAR-6 if omitted).
        scene: Obstacles and floor; may be set later with :meth:`set_scene`, or taken from the
            first episode's paper placement.
    """

    def __init__(self, robot: Oscar6 | None = None, scene: Scene | None = None) -> None:
        self.robot = Oscar6() if robot is None else robot
        self.scene = scene

    @abc.abstractmethod
    def set_scene(self, scene: Scene) -> None:
        """Draw ``scene`` (its floor and obstacles) instead of the current one."""

    @abc.abstractmethod
    def display(self, q: npt.ArrayLike) -> None:
        """Show the arm at configuration ``q`` [rad], shape (nq,)."""

    def show(self, q: npt.ArrayLike) -> None:
        """Alias of :meth:`display`."""
        self.display(q)

    @abc.abstractmethod
    def play(
        self,
        episodes: Episode | Sequence[Episode],
        *,
        labels: Sequence[str] | None = None,
        colors: Sequence[str | int | None] | None = None,
        move_duration_s: float = 0.25,
    ) -> float:
        """Animate one or more episodes of the same trial together; return the duration [s].

        Args:
            episodes: An episode, or several: the first is drawn solid, the others ghosted.
            labels: One legend label per episode.
            colors: One colour per episode (``None`` for the default).
            move_duration_s: Time one move takes in the animation [s].
        """

    @abc.abstractmethod
    def save_html(self, path: str | Path) -> Path:
        """Write a self-contained page of the current scene and animation; return the path."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the viewer's resources (servers it started, connections); idempotent."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


__all__ = ["BaseViewer"]
