"""The safety layer (cogad.safety): makes any multi-modal planner's output safe and hands it to a
controller. A numbered pipeline, one module per step (see `pipeline`).

May import: numpy, scipy, fcl, osqp, qpsolvers, casadi, ruckig. Never torch, never the network, never
the rest of cogad: it knows nothing of CogAD.
"""
