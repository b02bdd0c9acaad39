"""The simulator's edge: everything that knows highway-env.

Scenes and their expert, the world-to-ego frame conversion (highway-env's y points right; ours
left), the road map, the BEV sensor that rasterises what the ego would see, the episode recorder
that the data engine reads, the closed-loop driving adapter, and the navigation command and route
points a route gives. Everything leaves this package in the ego frame.

May import: numpy, highway-env, gymnasium, PIL, cogad.safety (the closed-loop adapter hands the
safety layer its containers). Never torch, never the rest of cogad.
"""
