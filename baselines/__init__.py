"""Baseline controllers for the OSCAR-6 reach task."""

__all__: list[str] = []
