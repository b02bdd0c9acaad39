"""CogAD composition root: data engine, model assembly, training, planning stack, evaluation, CLI."""

__version__ = "0.1.0"
