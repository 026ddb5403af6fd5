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
from oscar_kit.world.compiled import ArmKernel, HandKernel, LayoutReader, arm_kernel, hand_kernel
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
        kernel: ``"auto"`` (the compiled moves of :mod:`oscar_kit.world.compiled`, hand and
            full arm, where they apply; numpy elsewhere), ``"numpy"`` (always the numpy
            reference) or ``"compiled"`` (require the compiled move of the mode asked for;
            raise if it cannot run).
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
        self._kernels: dict[Mode, HandKernel | ArmKernel | None] = {}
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

    def layout_reader(self, layout: SensorLayout) -> LayoutReader | None:
        """The compiled reader of ``layout``'s noise-free sensors (in either mode: it reads
        the whole arm's body poses, as :meth:`layout_sensors`), or ``None`` where numpy reads
        them (``kernel="numpy"``, or a world the compiled full-arm move does not cover)."""
        if self.kernel_choice == "numpy":
            return None
        if "full_arm" not in self._kernels:
            self._kernels["full_arm"] = arm_kernel(self.motion("full_arm"), self.sensors)
        kernel = self._kernels["full_arm"]
        return kernel.layout_reader(layout) if isinstance(kernel, ArmKernel) else None

    def kernel(self, mode: Mode) -> HandKernel | ArmKernel | None:
        """The compiled move of ``mode``, or ``None`` where the numpy path runs.

        Hand mode: :class:`~oscar_kit.world.compiled.HandKernel`; full arm:
        :class:`~oscar_kit.world.compiled.ArmKernel`.

        Raises:
            DependencyNotInstalled: ``kernel="compiled"`` and the compiled move cannot run
                (no numba, or a world it does not cover).
        """
        check_mode(mode)
        if self.kernel_choice == "numpy":
            return None
        if mode not in self._kernels:
            kernel: HandKernel | ArmKernel | None
            if mode == "hand":
                kernel = hand_kernel(self.contacts(mode), self.sensors)
            else:
                kernel = arm_kernel(self.motion(mode), self.sensors)
            self._kernels[mode] = kernel
        if self._kernels[mode] is None and self.kernel_choice == "compiled":
            from oscar_kit.errors import DependencyNotInstalled

            links = "" if mode == "hand" else " with cylinder and sphere links"
            raise DependencyNotInstalled(
                f"the compiled {mode} move needs numba (pip install numba) and a world of "
                f"boxes on an arm of axis-aligned joints{links}; use kernel='auto' or 'numpy'"
            )
        return self._kernels[mode]


__all__ = ["KERNELS", "KernelChoice", "World"]
