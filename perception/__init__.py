"""Hierarchical perception: BEV encoder, per-task BEV adapters, DetTransformer, MapTransformer (issue 3)."""
