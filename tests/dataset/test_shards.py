import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import cogad.dataset.generate as generate_module
from cogad.dataset.generate import GeneratorConfig, ShardJob, generate, plan_jobs, run_job, default_seed_ranges
from cogad.dataset.keyframes import episode_samples
from cogad.sim.raster import BevSpec
from cogad.dataset.sample import SAMPLE_FIELDS, SampleLayout
from cogad.sim.scenes import UnknownSceneError, make_scene, scene_spec
from cogad.dataset.shards import (SCHEMA_VERSION, DatasetError, IncompleteDatasetWarning, ShardReader, stack_samples,
                                  write_shard)
from tests.dataset.synthetic import constant_velocity_log

SMALL = GeneratorConfig(scenes=("merge", "intersection"), seeds=default_seed_ranges({"train": 3, "val": 1, "test": 1}), episodes_per_shard=2)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_round_trip_through_a_shard(tmp_path):
    spec, layout = BevSpec(), SampleLayout()
    samples = episode_samples(constant_velocity_log(), spec, layout)
    columns = stack_samples(samples, (spec.num_channels, spec.height, spec.width))
    meta = write_shard(tmp_path / "shards/train/highway/shard-00000", columns, {"samples": len(samples), "seeds": [7], "episodes": [], "rejected": {}})
    manifest = {"schema_version": SCHEMA_VERSION, "generator": {"bev": {"height": spec.height, "width": spec.width}},
                "channel_names": list(spec.channel_names), "splits": {"train": {}},
                "shards": [{"path": "shards/train/highway/shard-00000", "split": "train", "samples": meta["samples"]}]}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    reader = ShardReader(tmp_path, "train", verify=True)
    assert len(reader) == len(samples)
    for i in (0, len(samples) // 2, len(samples) - 1):
        for name in SAMPLE_FIELDS:
            np.testing.assert_array_equal(getattr(reader[i], name), getattr(samples[i], name), err_msg=name)


def test_same_seed_same_bytes(tmp_path):
    for name in ("a", "b"):
        run_job(ShardJob(str(tmp_path / name), "train", "intersection", 0, (1, 2), SMALL))
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert a.keys() == b.keys() and a == b


def test_splits_never_share_seeds(tmp_path):
    jobs = plan_jobs(tmp_path, GeneratorConfig(seeds=default_seed_ranges({"train": 50, "val": 20, "test": 20})))
    seeds = {split: {s for j in jobs if j.split == split for s in j.seeds} for split in ("train", "val", "test")}
    assert not (seeds["train"] & seeds["val"]) and not (seeds["train"] & seeds["test"]) and not (seeds["val"] & seeds["test"])


def test_generate_then_resume_after_interruption(tmp_path, monkeypatch):
    reference = tmp_path / "reference"
    generate(reference, SMALL, workers=1, progress=False)

    interrupted = tmp_path / "interrupted"
    calls = {"n": 0}
    real_run_job = generate_module.run_job

    def dies_on_third(job):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real_run_job(job)

    monkeypatch.setattr(generate_module, "run_job", dies_on_third)
    with pytest.raises(KeyboardInterrupt):
        generate(interrupted, SMALL, workers=1, progress=False)
    partial = json.loads((interrupted / "manifest.json").read_text())
    assert not partial["complete"] and len(partial["shards"]) == 2
    with pytest.warns(IncompleteDatasetWarning, match="incomplete.*cogad data generate --out"):
        ShardReader(interrupted, "train")  # readable, but it says it is not the whole dataset
    (interrupted / "shards/train/merge/.tmp-shard-00001-deadbeef").mkdir()  # a half-written shard
    monkeypatch.setattr(generate_module, "run_job", real_run_job)
    manifest = generate(interrupted, SMALL, workers=1, progress=False)
    assert manifest["complete"]
    assert _files(interrupted) == _files(reference)  # nothing duplicated, nothing lost


def test_parallel_generation_matches_serial(tmp_path):
    config = GeneratorConfig(scenes=("merge",), seeds=default_seed_ranges({"train": 4}), episodes_per_shard=1)
    generate(tmp_path / "serial", config, workers=1, progress=False)
    generate(tmp_path / "parallel", config, workers=2, progress=False)
    assert _files(tmp_path / "serial") == _files(tmp_path / "parallel")


def test_rejected_episodes_are_kept_out_and_counted(tmp_path, monkeypatch):
    real = generate_module.record_episode

    def crash_odd_seeds(scene, seed, density, **kwargs):
        log = real(scene, seed, density, **kwargs)
        if seed % 2:
            return type(log)(**{**log.__dict__, "outcome": "crash"})
        return log

    monkeypatch.setattr(generate_module, "record_episode", crash_odd_seeds)
    config = GeneratorConfig(scenes=("merge",), seeds=default_seed_ranges({"train": 4}), episodes_per_shard=4)
    manifest = generate(tmp_path, config, workers=1, progress=False)
    assert manifest["splits"]["train"]["rejected"] == {"crash": 2}
    seeds = set(ShardReader(tmp_path, "train").column("seed").tolist())
    assert seeds == {0, 2}


def test_unknown_scene_lists_valid_ones():
    with pytest.raises(UnknownSceneError, match="highway, merge, roundabout, intersection, exit"):
        scene_spec("motorway")
    with pytest.raises(UnknownSceneError):
        GeneratorConfig(scenes=("highway", "parking-lot")).validate()


def test_bad_density_is_refused():
    with pytest.raises(ValueError, match="density"):
        make_scene("highway", 0, density=50.0)


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    generate(root, GeneratorConfig(scenes=("merge",), seeds=default_seed_ranges({"train": 2, "val": 1}), episodes_per_shard=1), workers=1, progress=False)
    return root


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_corrupted_shard_names_the_file(small_dataset, tmp_path):
    root = _copy(small_dataset, tmp_path / "ds")
    victim = next(root.glob("shards/train/merge/shard-00000/agents.npy"))
    victim.write_bytes(victim.read_bytes()[:200])  # truncated
    with pytest.raises(DatasetError, match="agents.npy.*rerun `cogad data generate`"):
        ShardReader(root, "train")


def test_flipped_bytes_are_caught_by_verify(small_dataset, tmp_path):
    root = _copy(small_dataset, tmp_path / "ds")
    victim = next(root.glob("shards/train/merge/shard-00001/ego_future.npy"))
    data = bytearray(victim.read_bytes())
    data[-3] ^= 0xFF
    victim.write_bytes(bytes(data))
    ShardReader(root, "train")  # shapes still fine
    with pytest.raises(DatasetError, match="ego_future.npy: checksum mismatch"):
        ShardReader(root, "train", verify=True)


def test_missing_shard_and_schema_mismatch(small_dataset, tmp_path):
    root = _copy(small_dataset, tmp_path / "ds")
    shutil.rmtree(root / "shards/val/merge/shard-00000")
    with pytest.raises(DatasetError, match="shard-00000: shard missing"):
        ShardReader(root, "val")
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["schema_version"] = 99
    (root / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="schema version 99"):
        ShardReader(root, "train")
    with pytest.raises(DatasetError, match="no manifest"):
        ShardReader(tmp_path / "nowhere", "train")


def test_resume_with_other_settings_is_refused(small_dataset, tmp_path):
    root = _copy(small_dataset, tmp_path / "ds")
    with pytest.raises(DatasetError, match="density"):
        generate(root, GeneratorConfig(scenes=("merge",), seeds=default_seed_ranges({"train": 2, "val": 1}), episodes_per_shard=1, density=2.0),
                 workers=1, progress=False)


def test_torch_dataset_and_collate(small_dataset):
    import torch
    from torch.utils.data import DataLoader

    from cogad.dataset.loader import DrivingDataset, collate_samples

    dataset = DrivingDataset(small_dataset, "train")
    loader = DataLoader(dataset, batch_size=4, collate_fn=collate_samples, num_workers=1)
    batch = next(iter(loader))
    spec = BevSpec()
    assert batch.raster.shape == (4, spec.num_channels, spec.height, spec.width)
    assert batch.raster.dtype == torch.float32 and set(batch.raster.unique().tolist()) <= {0.0, 1.0}
    assert batch.ego_future.shape == (4, 6, 3) and batch.agent_future.shape == (4, 48, 6, 3)
    assert batch.command.dtype == torch.int64
    np.testing.assert_array_equal(batch.ego_future[1].numpy(), dataset[1].ego_future)


def test_disk_size_per_sample_fits_20k_in_2gb(small_dataset):
    files = [p for p in small_dataset.rglob("*.npy")]
    total = sum(p.stat().st_size for p in files)
    samples = len(ShardReader(small_dataset, "train")) + len(ShardReader(small_dataset, "val"))
    assert total / samples * 20_000 < 2e9
