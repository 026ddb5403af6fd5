"""Viewers of the OSCAR-6 arm, its scene and its episodes (meshcat, live or as saved pages).

:class:`BaseViewer` is the interface (``display``/``show``, ``play``, ``save_html``,
``close``); :class:`MeshcatViewer` implements it on meshcat. Episodes save to and load from
``.npz`` (:func:`save_episode`, :func:`load_episode`); :func:`protocol_episode` re-runs one trial
of the test protocol. The ``oscar-kit view`` command is in :mod:`oscar_kit.viz.cli`.

The meshcat and ZMQ parts load on first use, so importing this package (and the CLI) stays fast.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from oscar_kit.viz.base import BaseViewer
from oscar_kit.viz.episodes import (
    check_episode_robot,
    is_episode_file,
    load_episode,
    load_episode_metadata,
    protocol_episode,
    save_episode,
)
from oscar_kit.viz.style import COLORS, ArmStyle, LegendEntry, resolve_color

if TYPE_CHECKING:
    from oscar_kit.viz.camera import Camera
    from oscar_kit.viz.meshcat_viewer import MeshcatViewer
    from oscar_kit.viz.server import MeshcatConnection, MeshcatServer, running_server_pids

_LAZY = {
    "Camera": "oscar_kit.viz.camera",
    "MeshcatViewer": "oscar_kit.viz.meshcat_viewer",
    "MeshcatConnection": "oscar_kit.viz.server",
    "MeshcatServer": "oscar_kit.viz.server",
    "running_server_pids": "oscar_kit.viz.server",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "COLORS",
    "ArmStyle",
    "BaseViewer",
    "Camera",
    "LegendEntry",
    "MeshcatConnection",
    "MeshcatServer",
    "MeshcatViewer",
    "check_episode_robot",
    "is_episode_file",
    "load_episode",
    "load_episode_metadata",
    "protocol_episode",
    "resolve_color",
    "running_server_pids",
    "save_episode",
]
