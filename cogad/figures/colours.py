"""One colour per kind of thing, in every figure: the BEV plan, the sample view, the closed-loop
GIFs and the profile plots. A reader who has learnt that orange is a predicted agent in one figure
finds it orange in the next."""
from __future__ import annotations

KIND_COLOURS = {
    "ego": "#2ca02c",                # the ego's box and its recorded (ground-truth) future
    "network_plan": "#9467bd",       # the network's raw plan: the chosen intent's modes
    "other_intents": "#c5b0d5",      # the best mode of each other likely intent
    "handoff": "#d62728",            # the safety layer's hand-off, the path the controller tracks
    "agent_truth": "#1f77b4",        # the agents as recorded (simulator truth, the raster's agents)
    "agent_predicted": "#ff7f0e",    # the network's detected agents and their forecasts
    "drivable": "#d9d9d9",
    "divider": "#f5c542",
    "boundary": "#525252",
    "centreline": "#969696",
}

KIND_LABELS = {
    "ego": "ego and its recorded future",
    "network_plan": "network plan (top intent, top 3 modes)",
    "other_intents": "best mode of the next 9 intents",
    "handoff": "hand-off (safety layer)",
    "agent_truth": "agents, recorded",
    "agent_predicted": "agents, predicted, with forecast",
}


def rgb(kind: str) -> tuple[int, int, int]:
    """The kind's colour as 0-255 RGB (for PIL)."""
    value = KIND_COLOURS[kind].lstrip("#")
    return tuple(int(value[k:k + 2], 16) for k in (0, 2, 4))
