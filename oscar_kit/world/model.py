"""One arm in a list of scenes, as the batched rules of the world see it.

:class:`World` bundles what a move needs, each built once and shared: the arm's batched
kinematics (:class:`~oscar_kit.world.kinematics.ChainKinematics`), the hand sensors in every
scene (:class:`~oscar_kit.world.sensors.BatchSensors`), and per collision mode the contact
queries (:class:`~oscar_kit.world.contacts.BatchContacts`) and the move rule
(:class:`~oscar_kit.world.motion.MoveChecker`). Every query takes a batch of configurations
with a scene index per row; the per-arm classes (:class:`oscar_kit.ReachTask`,
:class:`oscar_kit.ProximitySensors`) are batches of one over the same code.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Literal

from oscar_kit.collision import CollisionChecker, Mode, check_mode
from oscar_kit.errors import InvalidArgument, check_choice
from oscar_kit.robot import Oscar6
from oscar_kit.scene import Scene
from oscar_kit.world.compiled import HandKernel, hand_kernel
from oscar_kit.world.contacts import BatchContacts
from oscar_kit.world.kinematics import ChainKinematics
from oscar_kit.world.layout import LayoutSensors, SensorLayout
from oscar_kit.world.motion import MoveChecker
from oscar_kit.world.sensors import BatchSensors

KernelChoice = Literal["auto", "numpy", "compiled"]
#: The move implementations a :class:`World` can be asked for.
KERNELS: tuple[KernelChoice, ...] = ("auto", "numpy", "compiled")


class World:
    """One arm in a list of scenes.

    Args:
        robot: The arm.
        scenes: The scenes, indexed by the ``scene`` arguments of the queries.
        checkers: Prebuilt python-fcl checkers per mode, one per scene (built when needed
            otherwise).
        kernel: ``"auto"`` (the compiled hand-mode move of :mod:`oscar_kit.world.compiled`
            where it applies, numpy elsewhere), ``"numpy"`` (always the numpy reference) or
            ``"compiled"`` (require the compiled move in hand mode; raise if it cannot run).
    """

    def __init__(
        self,
        robot: Oscar6,
        scenes: Sequence[Scene],
        *,
        checkers: Mapping[Mode, Sequence[CollisionChecker]] | None = None,
        kernel: KernelChoice = "auto",
    ) -> None:
        check_choice("kernel", kernel, KERNELS)
        self.kernel_choice: KernelChoice = kernel
        self._kernels: dict[Mode, HandKernel | None] = {}
        self.robot = robot
        self.scenes = tuple(scenes)
        if not self.scenes:
            raise InvalidArgument("scenes must not be empty")
        self.kinematics = ChainKinematics(robot)
        self._checkers = dict(checkers or {})
        self._motion: dict[Mode, MoveChecker] = {}
        given = next((c[0] for c in self._checkers.values() if c), None)
        source = given if given is not None else self.contacts("hand").checkers[0]
        hand_radius = source.hand_radius_m
        self.sensors = BatchSensors(self.scenes, hand_radius_m=hand_radius)
        self._layouts: dict[SensorLayout, LayoutSensors] = {}

    def layout_sensors(self, layout: SensorLayout) -> LayoutSensors:
        """The (cached) sensors of a layout on this arm (read from the whole arm's body
        poses, :meth:`contacts` of ``"full_arm"``)."""
        key = layout.without_noise()
        if key not in self._layouts:
            contacts = self.contacts("full_arm")
            self._layouts[key] = LayoutSensors(
                self.scenes, key, contacts.body_names, contacts.capsule_radius
            )
        return self._layouts[key]

    def contacts(self, mode: Mode) -> BatchContacts:
        """The (cached) contact queries of ``mode``."""
        return self.motion(mode).contacts

    def motion(self, mode: Mode) -> MoveChecker:
        """The (cached) move rule of ``mode``."""
        check_mode(mode)
        if mode not in self._motion:
            contacts = BatchContacts(
                self.robot,
                self.scenes,
                mode,
                self.kinematics,
                checkers=self._checkers.get(mode),
            )
            self._motion[mode] = MoveChecker(contacts)
        return self._motion[mode]

    def kernel(self, mode: Mode) -> HandKernel | None:
        """The compiled move of ``mode``, or ``None`` where the numpy path runs.

        Raises:
            DependencyNotInstalled: ``kernel="compiled"`` and the compiled move cannot run
                (no numba, or a world it does not cover).
        """
        if self.kernel_choice == "numpy" or mode != "hand":
            return None
        if mode not in self._kernels:
            self._kernels[mode] = hand_kernel(self.contacts(mode), self.sensors)
            if self._kernels[mode] is None and self.kernel_choice == "compiled":
                from oscar_kit.errors import DependencyNotInstalled

                raise DependencyNotInstalled(
                    "the compiled move needs numba (pip install numba) and a hand-mode world of "
                    "boxes on an arm of axis-aligned joints; use kernel='auto' or 'numpy'"
                )
        return self._kernels[mode]


__all__ = ["KERNELS", "KernelChoice", "World"]
