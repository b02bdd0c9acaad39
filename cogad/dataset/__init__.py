"""The dataset: expert driving from cogad.sim recorded into versioned shards, and read back.

recorder (cogad.sim) -> keyframes (raster, ground truth, command) -> shards + manifest -> loader.
`sample` defines what one keyframe holds, `shards` the files (atomic, checksummed), `generate` the
parallel, resumable generator, `stats` the summary, `loader` the torch Dataset and batches.

May import: numpy, cogad.sim; torch only in `loader`, so that generation never imports torch.
"""
