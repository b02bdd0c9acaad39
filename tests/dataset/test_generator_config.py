"""Seed ranges per split, scene balance, and the agents recorded beyond the BEV."""
import numpy as np
import pytest

from cogad.dataset.generate import (
    GeneratorConfig, default_seed_ranges, parse_seed_range, plan_jobs, samples_per_episode,
)
from cogad.dataset.keyframes import episode_samples
from cogad.dataset.sample import SampleLayout
from cogad.sim.raster import BevSpec

from tests.dataset.synthetic import constant_velocity_log


def test_seed_ranges_parse_and_refuse_nonsense():
    assert parse_seed_range("2000000-2000099") == (2000000, 2000099)
    assert parse_seed_range("17") == (17, 17)
    for bad in ("abc", "5-3", "-3", "1-2-3", ""):
        with pytest.raises(ValueError, match="seed range"):
            parse_seed_range(bad)


def test_explicit_ranges_are_recorded_exactly(tmp_path):
    config = GeneratorConfig(scenes=("merge",), seeds={"train": (10, 14), "test": (500, 501)}, episodes_per_shard=2)
    config.validate()
    jobs = plan_jobs(tmp_path, config)
    assert [job.seeds for job in jobs if job.split == "train"] == [(10, 11), (12, 13), (14,)]
    assert [job.seeds for job in jobs if job.split == "test"] == [(500, 501)]


def test_overlapping_splits_are_refused():
    config = GeneratorConfig(scenes=("merge",), seeds={"train": (0, 99), "test": (50, 60)})
    with pytest.raises(ValueError, match="overlap"):
        config.validate()


def test_balance_gives_shorter_scenes_more_seeds():
    config = GeneratorConfig(scenes=("highway", "intersection"), seeds=default_seed_ranges({"train": 19}),
                             balance_scenes=True)
    config.validate()
    highway, intersection = config.scene_seeds("train", "highway"), config.scene_seeds("train", "intersection")
    assert highway == (0, 18)
    per_episode = samples_per_episode("highway") / samples_per_episode("intersection")
    assert intersection[1] + 1 == round(19 * per_episode)
    assert samples_per_episode("highway") > samples_per_episode("intersection")


def test_agents_outside_the_bev_are_kept_for_the_collision_check():
    spec = BevSpec()
    # an agent that stays 30 m behind: outside the BEV (20 m behind), yet recorded
    log = constant_velocity_log(speed=10.0, agent_offset=(-30.0, 0.0), agent_speed=10.0)
    sample = episode_samples(log, spec, SampleLayout())[0]
    assert sample.agents_nearby_mask.sum() == 1 and sample.agents_mask.sum() == 0
    assert np.all(sample.agent_future_mask[0])


def test_steering_noise_reaches_the_training_split_only_and_keys_the_dataset(tmp_path, monkeypatch):
    import cogad.dataset.generate as generate_module
    from cogad.dataset.generate import generate
    from cogad.sim.recorder import SteeringNoise

    real, seen = generate_module.record_episode, []

    def recording(scene, seed, density, **kwargs):
        seen.append((seed, kwargs["noise"].peak_rad))
        return real(scene, seed, density, **kwargs)

    monkeypatch.setattr(generate_module, "record_episode", recording)
    noisy = GeneratorConfig(scenes=("merge",), seeds=default_seed_ranges({"train": 1, "val": 1}),
                            steering_noise=SteeringNoise(peak_rad=0.05))
    generate(tmp_path, noisy, workers=1, progress=False)
    assert sorted(seen) == [(0, 0.05), (1_000_000, 0.0)]
    assert noisy.content_key()["steering_noise"]["peak_rad"] == 0.05
    assert "steering_noise" not in GeneratorConfig().content_key()  # datasets written before it still resume


def test_stop_noise_adds_a_second_run_of_training_episodes_only_and_keys_the_dataset(tmp_path, monkeypatch):
    import json

    import cogad.dataset.generate as generate_module
    from cogad.dataset.generate import generate, rejected_total
    from cogad.dataset.keyframes import keyframe_steps
    from cogad.sim.recorder import StopNoise

    real, seen = generate_module.record_episode, []

    def recording(scene, seed, density, **kwargs):
        seen.append((seed, kwargs.get("stops", StopNoise()).due_by_s))
        return real(scene, seed, density, **kwargs)

    monkeypatch.setattr(generate_module, "record_episode", recording)
    config = GeneratorConfig(scenes=("intersection",), seeds={"train": (10001, 10001), "val": (1_000_000, 1_000_000)},
                             stop_noise=StopNoise(due_by_s=6.0))
    manifest = generate(tmp_path, config, workers=1, progress=False)
    assert sorted(seen) == [(10001, 0.0), (10001, 6.0), (1_000_000, 0.0)]
    meta = json.loads(next((tmp_path / "shards" / "train").rglob("meta.json")).read_text())
    episode = meta["episodes"][0]
    plain = keyframe_steps(real("intersection", 10001, 1.0), config.layout, config.bev)  # the run without the stop
    assert episode["samples"] == len(plain) and episode["samples_after_stop"] > 0
    assert manifest["splits"]["train"]["samples"] == len(plain) + episode["samples_after_stop"]
    assert config.content_key()["stop_noise"]["due_by_s"] == 6.0
    assert "stop_noise" not in GeneratorConfig().content_key()  # datasets written before it still resume
    # a rejected second run keeps its episode in
    fake = {"splits": {"train": {"rejected": {"crash": 2, "crash_after_stop": 3}}}}
    assert rejected_total(fake) == {"crash": 2}
