"""Intent planning: online K-means intent anchors, ego queries, ego-BEV transformer, intent head (issue 3)."""
