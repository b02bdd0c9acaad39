"""The compiled screening loops: the same results whatever the layout and types of their inputs and
whatever the size of their output buffers (the verdicts themselves are checked against shapely and
FCL in test_screening_oracle)."""
import numpy as np

from cogad.benchmarks.safety_scene import highway_scene
from cogad.safety import screening_kernels
from cogad.safety.config import SafetyConfig
from cogad.safety.densify import densify
from cogad.safety.screening import AgentTracks, agent_tracks, screen

FIELDS = ("collides", "first_collision_s", "hit_agent", "hit_mode", "risk", "min_clearance_m")


def _scene(seed: int = 3):
    config = SafetyConfig()
    candidates, agents, ego = highway_scene(seed)
    dense = densify(candidates.waypoints, candidates.dt, ego.speed, config.dt, config.horizon_s)
    return dense, agent_tracks(agents, dense.t, config.min_confidence, config.min_mode_prob)


def _same(a, b) -> None:
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.fcl_calls == b.fcl_calls


def test_the_scene_has_collisions_near_misses_and_clear_candidates():
    dense, tracks = _scene()
    result = screen(dense, tracks, 5.0, 2.0)
    assert result.collides.any() and not result.collides.all()
    clear = result.min_clearance_m[~result.collides]
    assert np.isfinite(clear).any() and (clear > 0).all()


def test_buffers_too_small_at_first_give_the_same_result(monkeypatch):
    dense, tracks = _scene()
    reference = screen(dense, tracks, 5.0, 2.0)
    monkeypatch.setattr(screening_kernels._Buffers, "near", 8)
    monkeypatch.setattr(screening_kernels._Buffers, "touch", 2)
    _same(screen(dense, tracks, 5.0, 2.0), reference)
    assert screening_kernels._Buffers.near > 8 and screening_kernels._Buffers.touch > 2  # grown, for the next call


def test_strided_views_and_integer_sizes_give_the_same_result():
    dense, tracks = _scene()
    reference = screen(dense, tracks, 5.0, 2.0, 2.0)
    # every array a strided view of a larger one, and the ego's sizes and the reach as integers
    def strided(a):
        wide = np.repeat(np.asarray(a)[..., None], 2, axis=-1)
        return wide[..., 0]

    views = AgentTracks(strided(tracks.xy), strided(tracks.yaw), strided(tracks.length), strided(tracks.width),
                        tracks.agent, tracks.mode, tracks.weight)
    assert not views.length.flags.c_contiguous
    _same(screen(dense, views, 5, 2, 2), reference)
