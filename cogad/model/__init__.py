"""The CogAD network assembled from cogad.perception, cogad.intent_planner and
cogad.trajectory_planner: its config and presets, the typed PlanOutput, the losses, and checkpoints
(safetensors and JSON, loaded without pickles).

May import: torch, the network packages, cogad.sim (the BEV spec), cogad.dataset (batches).
"""
