import sys
from pathlib import Path

# Let tests import their helpers (tests/data/synthetic.py) by package path.
sys.path.insert(0, str(Path(__file__).resolve().parent))

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """One recorded merge episode per split (about 20 samples each), shared by the training tests."""
    from cogad.data.generate import GeneratorConfig, generate

    root = tmp_path_factory.mktemp("tiny_dataset")
    generate(root, GeneratorConfig(scenes=("merge",), episodes={"train": 1, "val": 1, "test": 1}), workers=1,
             progress=False)
    return root
