"""Intent planning (cogad.intent_planner): intent anchors refined by online K-means, the ego query
E_ego + E_cmd + E_intent, the ego-BEV transformer, the intent head and its grounding loss, and the
four inference modes.

May import: torch, cogad.perception.
"""
