"""The CogAD network assembled from cogad.perception, cogad.intent_planner and
cogad.trajectory_planner: its config and presets, the typed PlanOutput, the losses, checkpoints
(safetensors and JSON, loaded without pickles), the ONNX export and its onnxruntime session
(`onnx`), and the `Network` protocol both backends answer to, with the device choice (`backends`).

May import: torch, onnx, onnxruntime, the network packages, cogad.sim (the BEV spec), cogad.dataset
(batches).
"""
