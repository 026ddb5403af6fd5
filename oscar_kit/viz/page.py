"""The viewer's pages: meshcat's self-contained page with the colour key, and Jupyter cells.

:func:`static_html` adds the title and the HTML colour key
(:func:`~oscar_kit.viz.style.legend_html`) to the page a meshcat server returns for its scene
(``get_scene``), which plays the animation with no server; :func:`save_html` writes it.
:func:`jupyter_cell` shows a live server's page in an iframe with the key, :func:`render_static`
a static page (both need IPython).
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from oscar_kit.errors import ViewerError
from oscar_kit.viz.style import LegendEntry, legend_html, legend_title


def static_html(scene_page: str, title: str, legend: Sequence[LegendEntry]) -> str:
    """meshcat's page ``scene_page`` titled ``title`` and with the colour key ``legend``.

    Raises:
        ViewerError: The page has no ``</body>`` to put the key before.
    """
    page = scene_page.replace(
        "<title>MeshCat</title>", f"<title>{html.escape(legend_title(title, legend))}</title>", 1
    )
    overlay = legend_html(title, legend)
    marker = "</body>"
    cut = page.rfind(marker)
    if cut < 0:
        raise ViewerError("meshcat returned a page without </body>; cannot add the legend")
    return page[:cut] + overlay + "\n" + page[cut:]


def save_html(page: str, path: str | Path) -> Path:
    """Write the page ``page`` to ``path`` (parent folders are created); return it."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page, encoding="utf-8")
    return out


def jupyter_cell(url: str, title: str, legend: Sequence[LegendEntry], height: int = 480) -> Any:
    """The live page at ``url`` in a Jupyter cell (an iframe ``height`` px high) with the key."""
    from IPython.display import HTML

    src = html.escape(url, quote=True)
    return HTML(
        f"<div>{legend_html(title, legend).replace('position:absolute', '')}"
        f'<div style="height:{int(height)}px;width:100%;resize:both;overflow:hidden">'
        f'<iframe src="{src}" style="width:100%;height:100%;border:none"></iframe>'
        "</div></div>"
    )


def render_static(page: str, height: int = 480) -> Any:
    """The self-contained page ``page`` in a Jupyter cell (an iframe ``height`` px high)."""
    from IPython.display import HTML

    srcdoc = html.escape(page, quote=True)
    return HTML(
        f'<div style="height:{int(height)}px;width:100%;resize:both;overflow:hidden">'
        f'<iframe srcdoc="{srcdoc}" style="width:100%;height:100%;border:none"></iframe>'
        "</div>"
    )


__all__ = ["jupyter_cell", "render_static", "save_html", "static_html"]
