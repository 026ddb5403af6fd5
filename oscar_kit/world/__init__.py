"""The world a move happens in, as batched rules: kinematics, sensors, contacts, motion.

* :mod:`~oscar_kit.world.kinematics`: forward kinematics of many configurations at once,
  bit-identical to Pinocchio's;
* :mod:`~oscar_kit.world.sensors`: the six hand proximity sensors;
* :mod:`~oscar_kit.world.contacts`: floor, obstacle and self contacts (vectorised broad phase,
  python-fcl narrow phase, :mod:`~oscar_kit.world.geometry`);
* :mod:`~oscar_kit.world.motion`: whether a move is allowed (limits, sub-steps, contacts);
* :class:`World`: one arm in a list of scenes, with all of the above built once.

Every function takes a leading batch axis; the per-arm API (:class:`oscar_kit.ReachTask`,
:class:`oscar_kit.ProximitySensors`) is a batch of one over it. The python-fcl checker
(:class:`oscar_kit.CollisionChecker`) is the exact narrow phase the contacts confirm with.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from oscar_kit.world.model import World


def __getattr__(name: str) -> Any:
    # Lazy: the per-arm modules (``oscar_kit.sensors``, ``oscar_kit.collision``) import the
    # world's modules, and ``World`` imports them back.
    if name == "World":
        from oscar_kit.world.model import World

        return World
    raise AttributeError(f"module 'oscar_kit.world' has no attribute {name!r}")


__all__ = ["World"]
