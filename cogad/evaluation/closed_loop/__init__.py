"""Closed-loop evaluation: planners behind one Planner protocol drive highway-env (cogad.sim) at
10 Hz through a tracking controller; per-episode scores and a summary per scene and planner.

May import: numpy, cogad.sim, cogad.stack, cogad.safety, cogad.dataset (atomic JSON), cogad.figures.
"""
