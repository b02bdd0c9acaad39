"""Evaluation: `open_loop` (L2, collisions and the rest under named protocols, on dataset samples)
and `closed_loop` (driving highway-env with interchangeable planners).

May import: everything in cogad but the CLI.
"""
