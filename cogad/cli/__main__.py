"""`python -m cogad.cli` (what torchrun launches for DDP training)."""
import sys

from cogad.cli import main

sys.exit(main())
