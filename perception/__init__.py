"""Hierarchical perception (cogad.perception): BEV encoder, per-task BEV adapters, DetTransformer,
MapTransformer, their heads and matching losses.

May import: torch. Never the rest of cogad.
"""
