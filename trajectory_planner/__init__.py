"""Trajectory planning (cogad.trajectory_planner): shared mode embeddings, the cross-task instance
interaction, the trajectory and motion heads, the route frame plans may be regressed in,
winner-takes-all and VAD's constraint losses.

May import: torch, cogad.perception, cogad.intent_planner.
"""
