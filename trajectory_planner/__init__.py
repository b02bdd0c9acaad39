"""Trajectory planning: shared mode embeddings, cross-task instance interaction, WTA heads (issue 3)."""
