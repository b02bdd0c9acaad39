"""Evaluation: open-loop metrics under named protocols (and, later, closed-loop driving)."""
