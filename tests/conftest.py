import sys
from pathlib import Path

# Let tests import their helpers (tests/data/synthetic.py) by package path.
sys.path.insert(0, str(Path(__file__).resolve().parent))
