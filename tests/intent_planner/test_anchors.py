import torch

from cogad.intent_planner.anchors import OnlineKMeansAnchors


def _planted(n_per: int = 200, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    t = torch.arange(1, 7, dtype=torch.float32)[:, None] / 6
    ends = torch.tensor([[30.0, 0.0], [25.0, 8.0], [25.0, -8.0], [10.0, 0.0], [40.0, 3.0]])
    centres = ends[:, None, :] * t[None]  # (5, 6, 2)
    data = centres.repeat_interleave(n_per, 0) + 0.3 * torch.randn(5 * n_per, 6, 2, generator=gen)
    return centres, data[torch.randperm(len(data), generator=gen)]


def test_online_kmeans_recovers_planted_clusters():
    centres, data = _planted()
    anchors = OnlineKMeansAnchors(num_anchors=5, steps=6, seed=1, usage_decay=0.9)
    opt = torch.optim.Adam(anchors.parameters(), lr=0.5)
    for step in range(400):
        batch = data[(step * 64) % len(data):][:64]
        loss, _ = anchors.kmeans_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 10 == 0:
            anchors.reseed_dead(batch)
    # each planted centre has an anchor within 1 m (ADE), and the final loss is the noise floor
    d = (anchors.anchors.detach()[None] - centres[:, None]).norm(dim=-1).mean(-1)  # (5 centres, 5 anchors)
    assert d.min(dim=1).values.max() < 1.0
    final, labels = anchors.kmeans_loss(data)
    assert final.item() < 0.5
    assert len(labels.unique()) == 5


def test_assign_picks_nearest_anchor_and_respects_mask():
    anchors = OnlineKMeansAnchors(num_anchors=2, steps=3)
    with torch.no_grad():
        anchors.anchors.copy_(torch.tensor([[[1.0, 0], [2, 0], [3, 0]], [[1.0, 0], [2, 0], [30, 0]]]))
    future = torch.tensor([[[1.0, 0], [2, 0], [29, 0]]])
    assert anchors.assign(future).item() == 1
    mask = torch.tensor([[True, True, False]])
    d = anchors.distances(future, mask)
    assert torch.allclose(d, torch.zeros(1, 2))


def test_dead_anchor_is_reseeded_onto_far_data():
    anchors = OnlineKMeansAnchors(num_anchors=3, steps=2)
    anchors.usage[:] = torch.tensor([0.5, 0.5, 0.0])
    far = torch.tensor([[[100.0, 50.0], [200.0, 100.0]], [[1.0, 0.0], [2.0, 0.0]]])
    assert anchors.reseed_dead(far) == 1
    assert torch.equal(anchors.anchors[2].detach(), far[0])


def test_initialise_from_finds_the_planted_clusters_at_once():
    centres, data = _planted()
    anchors = OnlineKMeansAnchors(num_anchors=5, steps=6, seed=1)
    anchors.initialise_from(data, seed=0)
    d = (anchors.anchors.detach()[None] - centres[:, None]).norm(dim=-1).mean(-1)
    assert d.min(dim=1).values.max() < 0.2  # every planted centre has its anchor, without a training step
    again = OnlineKMeansAnchors(num_anchors=5, steps=6, seed=7)
    again.initialise_from(data, seed=0)
    assert torch.equal(again.anchors, anchors.anchors)  # deterministic given the seed


def test_initialise_from_reaches_highway_futures():
    # futures at 30 m/s end at 90 m, beyond any random initial anchor
    t = torch.arange(1, 7, dtype=torch.float32) * 0.5
    speeds = torch.linspace(5.0, 30.0, 200)
    futures = torch.stack([speeds[:, None] * t, torch.zeros(200, 6)], dim=-1)
    anchors = OnlineKMeansAnchors(num_anchors=10, steps=6)
    anchors.initialise_from(futures)
    assert anchors.anchors[:, -1, 0].max() > 80.0
    assert anchors.assign(futures).unique().numel() == 10


def test_initialise_from_refuses_too_few_futures():
    import pytest

    with pytest.raises(ValueError, match="at least 5 futures"):
        OnlineKMeansAnchors(num_anchors=5, steps=6).initialise_from(torch.zeros(3, 6, 2))
