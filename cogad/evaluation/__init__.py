"""Evaluation: `open_loop` (L2, collisions and the rest under named protocols, on dataset samples)
and `closed_loop` (driving highway-env with interchangeable planners); `tables` holds the Markdown
cells both print (a value not measured reads n/a, never nan).

May import: everything in cogad but the CLI.
"""
