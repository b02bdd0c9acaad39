"""The scenario data engine: expert driving recorded from highway-env into versioned shards.

recorder -> keyframes (raster, ground truth, command) -> shards (+ manifest) -> dataset (torch).
The torch side lives in cogad.data.dataset so that generation never imports torch.
"""
