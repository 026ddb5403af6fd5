"""Hierarchical SANE (Moriarty & Miikkulainen 1996) for the OSCAR-6 controller networks."""

from oscar_kit.sane.algorithm import Generation, GenomeBatch, HierarchicalSANE
from oscar_kit.sane.params import SANEParams
from oscar_kit.sane.state import SANEState

__all__ = ["Generation", "GenomeBatch", "HierarchicalSANE", "SANEParams", "SANEState"]
