"""Training the network: AdamW with warm-up and cosine annealing, validation each epoch, resumable
checkpoints, TensorBoard scalars, DDP under torchrun.

May import: torch, cogad.model, cogad.dataset.
"""
