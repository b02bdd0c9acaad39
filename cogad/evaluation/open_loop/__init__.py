"""Open-loop evaluation on dataset samples: L2 and box collisions under the ST-P3/VAD and UniAD
protocols, feasibility, intent accuracy, detection and map AP, beside a constant-velocity baseline.

May import: numpy, torch, cogad.model, cogad.dataset, cogad.stack, cogad.safety.
"""
