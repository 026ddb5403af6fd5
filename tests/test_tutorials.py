"""Every tutorial runs top to bottom (as a notebook, on the small budget) and its notebook twin
is in sync with its script."""

from __future__ import annotations

import os
from pathlib import Path

import jupytext
import nbformat
import pytest
from nbclient import NotebookClient

TUTORIALS = sorted((Path(__file__).resolve().parent.parent / "tutorials").glob("[0-9][0-9]_*.py"))


def _sources(notebook: nbformat.NotebookNode) -> list[tuple[str, str]]:
    return [(c.cell_type, c.source.strip()) for c in notebook.cells]


def test_tutorials_are_numbered() -> None:
    numbers = [int(p.name[:2]) for p in TUTORIALS]
    assert numbers == list(range(1, len(numbers) + 1)) and len(numbers) >= 5


@pytest.mark.parametrize("script", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_runs_and_twin_is_in_sync(
    script: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    twin = script.with_suffix(".ipynb")
    assert twin.is_file(), f"{twin.name} missing: run `jupytext --to ipynb {script}`"
    from_script = jupytext.read(script)
    stored = nbformat.read(twin, as_version=4)
    assert _sources(stored) == _sources(from_script), f"{twin.name} is out of date"
    monkeypatch.setenv("OSCAR_KIT_BUDGET", "small")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    # What a tutorial writes for its reader (its output folders, the meshcat server's log)
    # goes to this test's own folder, not to the machine's /tmp.
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    client = NotebookClient(
        from_script,
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": str(script.parent)}},
    )
    client.execute(env=dict(os.environ))
    errors = [
        o
        for c in from_script.cells
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]
    assert not errors
