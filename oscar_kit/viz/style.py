"""Colours of the viewers and the colour key (legend) they show.

One fixed scheme, chosen so every kind of object has its own hue (the browser test relies on
it): the arm in its URDF colours (orange links, grey base column, blue hand), compared arms as
ghosts in other colours, obstacles purple, the target green, contacts red, sensor rays gold.
Colours are given by name (:data:`COLORS`), as ``"#rrggbb"`` or as a 24-bit integer.
"""

from __future__ import annotations

import html
import re
from collections.abc import Sequence
from dataclasses import dataclass

from oscar_kit.errors import InvalidArgument, UnknownName

#: Named colours, as 24-bit RGB integers.
COLORS: dict[str, int] = {
    "orange": 0xED7D21,
    "teal": 0x17BECF,
    "blue": 0x1F5FD0,
    "pink": 0xF06EAA,
    "brown": 0x8C564B,
    "olive": 0x9A9A1E,
    "black": 0x222222,
    "grey": 0x8C9199,
    "white": 0xFFFFFF,
    "purple": 0x7B2FBE,
    "green": 0x19B34A,
    "red": 0xFF0000,
    "gold": 0xFFC000,
}

#: Key colour of an arm drawn in its URDF colours (the OSCAR-6 links are orange).
URDF_ARM_COLOR = COLORS["orange"]
#: Obstacles.
OBSTACLE_COLOR = COLORS["purple"]
#: The target marker.
TARGET_COLOR = COLORS["green"]
#: Links (and obstacles) in contact at the refused move of a collision or illegal move.
CONTACT_COLOR = COLORS["red"]
#: Sensor rays.
SENSOR_COLOR = COLORS["gold"]
#: Collision geometry (translucent shells).
COLLISION_GEOMETRY_COLOR = 0x00A0A0
#: The floor and its grid lines.
FLOOR_COLOR = 0xD8D8D4
FLOOR_LINE_COLOR = 0xB4B4AE
#: Page background, top and bottom of the gradient (RGB in 0..1).
BACKGROUND_TOP = (1.0, 1.0, 1.0)
BACKGROUND_BOTTOM = (0.86, 0.88, 0.91)

#: Colours of the second, third, ... arm of a comparison.
COMPARE_COLORS = ("teal", "blue", "pink", "brown", "olive")
#: Opacity of a compared (ghosted) arm.
GHOST_OPACITY = 0.45

_HEX = re.compile(r"^#?([0-9a-fA-F]{6})$")


def resolve_color(color: str | int) -> int:
    """A colour as a 24-bit RGB integer.

    Args:
        color: A name from :data:`COLORS`, ``"#rrggbb"``, or an integer in ``0..0xFFFFFF``.

    Raises:
        UnknownName: An unknown colour name (the message lists the valid ones).
        InvalidArgument: An integer out of range or a value of another type.
    """
    if isinstance(color, bool):
        raise InvalidArgument(f"a colour is a name, '#rrggbb' or an integer, got {color!r}")
    if isinstance(color, int):
        if not 0 <= color <= 0xFFFFFF:
            raise InvalidArgument(f"an integer colour must be in 0..0xFFFFFF, got {color!r}")
        return color
    if isinstance(color, str):
        key = color.strip().lower()
        if key in COLORS:
            return COLORS[key]
        match = _HEX.match(key)
        if match and key.startswith("#"):
            return int(match.group(1), 16)
        raise UnknownName("color", color, [*COLORS, "#rrggbb"])
    raise InvalidArgument(f"a colour is a name, '#rrggbb' or an integer, got {color!r}")


def color_hex(color: int) -> str:
    """``"#rrggbb"`` of a 24-bit colour."""
    return f"#{color:06x}"


def rgba_to_int(rgba: Sequence[float]) -> int:
    """A 24-bit colour from RGB(A) components in 0..1 (alpha ignored)."""
    r, g, b = (min(max(round(float(c) * 255.0), 0), 255) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


@dataclass(frozen=True)
class ArmStyle:
    """How one arm is drawn.

    Attributes:
        color: ``None`` for the URDF colours, else every visual shape in this colour.
        opacity: 1 for a solid arm; below 1 a ghost.
    """

    color: int | None = None
    opacity: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.opacity <= 1.0:
            raise InvalidArgument(f"opacity must be in (0, 1], got {self.opacity!r}")

    @property
    def key_color(self) -> int:
        """The colour that stands for this arm in the legend and its trail."""
        return URDF_ARM_COLOR if self.color is None else self.color

    @classmethod
    def for_index(cls, index: int, color: str | int | None = None) -> ArmStyle:
        """The default style of the ``index``-th arm of a scene (0 solid, the others ghosts).

        Args:
            index: Position of the arm among the episodes shown together.
            color: Override of the colour (name, ``"#rrggbb"`` or integer); the first arm keeps
                its URDF colours when ``None``.
        """
        if index == 0:
            return cls(None if color is None else resolve_color(color), 1.0)
        default = COMPARE_COLORS[(index - 1) % len(COMPARE_COLORS)]
        return cls(resolve_color(default if color is None else color), GHOST_OPACITY)


@dataclass(frozen=True)
class LegendEntry:
    """One line of the colour key.

    Attributes:
        label: What the colour stands for.
        color: 24-bit colour.
        detail: Extra words (outcome, distance, ...), may be empty.
        ghost: Whether it is drawn semi-transparent.
    """

    label: str
    color: int
    detail: str = ""
    ghost: bool = False


def legend_text(title: str, entries: Sequence[LegendEntry]) -> str:
    """The colour key as plain text, one entry a line."""
    lines = [title]
    for e in entries:
        ghost = ", ghost" if e.ghost else ""
        detail = f": {e.detail}" if e.detail else ""
        lines.append(f"  {color_hex(e.color)} ({_name_of(e.color)}{ghost}) {e.label}{detail}")
    return "\n".join(lines)


def legend_title(title: str, entries: Sequence[LegendEntry]) -> str:
    """A one-line colour key for a page title."""
    parts = [f"{e.label} {_name_of(e.color)}" for e in entries]
    return f"{title} | " + ", ".join(parts)


def legend_html(title: str, entries: Sequence[LegendEntry]) -> str:
    """The colour key as an HTML overlay (a ``div`` with its own style), for saved pages."""
    rows = []
    for e in entries:
        opacity = GHOST_OPACITY if e.ghost else 1.0
        swatch = (
            f'<span style="display:inline-block;width:14px;height:14px;margin-right:6px;'
            f"vertical-align:middle;border:1px solid #555;background:{color_hex(e.color)};"
            f'opacity:{opacity}"></span>'
        )
        detail = f' <span style="color:#555">{html.escape(e.detail)}</span>' if e.detail else ""
        rows.append(f"<div>{swatch}{html.escape(e.label)}{detail}</div>")
    return (
        '<div id="oscar-legend" style="position:absolute;left:8px;top:8px;z-index:10;'
        "background:rgba(255,255,255,0.88);border:1px solid #999;border-radius:4px;"
        'padding:6px 10px;font:13px/1.5 sans-serif;color:#111;pointer-events:none">'
        f"<div><b>{html.escape(title)}</b></div>{''.join(rows)}</div>"
    )


def _name_of(color: int) -> str:
    for name, value in COLORS.items():
        if value == color:
            return name
    return color_hex(color)


__all__ = [
    "BACKGROUND_BOTTOM",
    "BACKGROUND_TOP",
    "COLLISION_GEOMETRY_COLOR",
    "COLORS",
    "COMPARE_COLORS",
    "CONTACT_COLOR",
    "FLOOR_COLOR",
    "FLOOR_LINE_COLOR",
    "GHOST_OPACITY",
    "OBSTACLE_COLOR",
    "SENSOR_COLOR",
    "TARGET_COLOR",
    "URDF_ARM_COLOR",
    "ArmStyle",
    "LegendEntry",
    "color_hex",
    "legend_html",
    "legend_text",
    "legend_title",
    "resolve_color",
    "rgba_to_int",
]
