from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """One recorded merge episode per split (about 20 samples each), shared by the training tests."""
    from cogad.dataset.generate import GeneratorConfig, generate, default_seed_ranges

    root = tmp_path_factory.mktemp("tiny_dataset")
    generate(root, GeneratorConfig(scenes=("merge",), seeds=default_seed_ranges({"train": 1, "val": 1, "test": 1})), workers=1,
             progress=False)
    return root
