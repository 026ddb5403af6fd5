"""The compute budget of tutorials and demos: ``OSCAR_KIT_BUDGET=small`` in tests and CI."""

from __future__ import annotations

import os

from oscar_kit.errors import UnknownName

BUDGETS = ("small", "full")


def tutorial_budget() -> str:
    """``"small"`` or ``"full"`` (the default), from the ``OSCAR_KIT_BUDGET`` variable."""
    value = os.environ.get("OSCAR_KIT_BUDGET", "full")
    if value not in BUDGETS:
        raise UnknownName("OSCAR_KIT_BUDGET value", value, BUDGETS)
    return value


__all__ = ["BUDGETS", "tutorial_budget"]
