"""The planning stack: where the network meets the safety layer.

`inputs` turns a PlanOutput's tensors into the safety layer's numpy containers (the only place where
that happens), `occupancy` reads agents off the raster's own occupancy and checks the detections
against it, `lane_following` forecasts those agents along the map's lanes, `planner` composes network and safety layer into one planner called once per tick, and
`mcap_log` writes the ticks' hand-offs and scenes as ROS 2 messages into MCAP files.

May import: torch, mcap, cogad.model, cogad.sim (the BEV spec, frames, road-map lines), cogad.safety, cogad.intent_planner,
cogad.figures.colours (the palette its logs share with the figures).
"""
