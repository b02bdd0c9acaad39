import pytest
import torch

from cogad.perception.bev_encoder import BevAdapter, RasterBevEncoder, flatten_bev
from cogad.perception.detection import DetTransformer, detection_loss
from cogad.perception.mapping import MapTransformer, map_loss, polyline_distance
from cogad.perception.matching import hungarian_match


def _targets(b=2, seed=0):
    gen = torch.Generator().manual_seed(seed)
    agents = torch.zeros(b, 5, 7)
    agents[..., :2] = (torch.rand(b, 5, 2, generator=gen) - 0.5) * torch.tensor([50.0, 25.0])
    agents[..., 2] = torch.rand(b, 5, generator=gen) * 6 - 3
    agents[..., 3:5] = torch.tensor([5.0, 2.0])
    agents[..., 5] = torch.rand(b, 5, generator=gen) * 20
    agent_mask = torch.tensor([[1, 1, 1, 0, 0], [1, 0, 0, 0, 0]], dtype=torch.bool)[:b]
    pts = (torch.rand(b, 4, 10, 2, generator=gen) - 0.5) * 20
    classes = torch.randint(0, 3, (b, 4), generator=gen)
    map_mask = torch.tensor([[1, 1, 0, 0], [0, 0, 0, 0]], dtype=torch.bool)[:b]
    return agents, agent_mask, pts, classes, map_mask


@pytest.mark.parametrize("adapter", [True, False])
def test_perception_contract_every_parameter_gets_gradient(adapter):
    torch.manual_seed(0)
    dim = 32
    enc = RasterBevEncoder(11, dim, 16, 16)
    adapters = torch.nn.ModuleList([BevAdapter(dim, adapter) for _ in range(2)])
    det = DetTransformer(dim, 4, 1, num_queries=8, num_classes=2, x_range=(-20.0, 100.0), y_range=(-24.0, 24.0))
    mp = MapTransformer(dim, 4, 1, num_elements=6, points_per_element=10, num_classes=3, x_range=(-20.0, 100.0), y_range=(-24.0, 24.0))
    raster = (torch.rand(2, 11, 100, 100) > 0.9).float()
    bev = enc(raster)
    assert bev.shape == (2, dim, 16, 16)
    d = det(flatten_bev(adapters[0](bev)))
    m = mp(flatten_bev(adapters[1](bev)))
    assert d.boxes.shape == (2, 8, 4) and d.logits.shape == (2, 8, 3) and d.features.shape == (2, 8, dim)
    assert m.points.shape == (2, 6, 10, 2) and m.logits.shape == (2, 6, 4)
    for xy in (d.boxes[..., :2], m.points):  # inside the (off-centre) BEV
        assert torch.all((xy[..., 0] >= -20) & (xy[..., 0] <= 100) & (xy[..., 1] >= -24) & (xy[..., 1] <= 24))
    agents, amask, pts, cls, mmask = _targets()
    loss = detection_loss(d, agents, amask)[0] + map_loss(m, pts, cls, mmask)[0]
    assert torch.isfinite(loss)
    loss.backward()
    params = [*enc.named_parameters(), *adapters.named_parameters(), *det.named_parameters(), *mp.named_parameters()]
    missing = [n for n, p in params if p.grad is None or not torch.isfinite(p.grad).all() or p.grad.abs().sum() == 0]
    assert not missing, missing


def test_hungarian_match_finds_the_optimal_assignment():
    cost = torch.tensor([[[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]]])
    (rows, cols), = hungarian_match(cost, torch.ones(1, 3, dtype=torch.bool))
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(0, 1), (1, 0), (2, 2)]
    (rows, cols), = hungarian_match(cost, torch.tensor([[False, True, False]]))
    assert rows.tolist() == [1] and cols.tolist() == [1]


def test_polyline_distance_ignores_direction():
    line = torch.linspace(0, 10, 5)[:, None].repeat(1, 2)[None, None]
    assert polyline_distance(line, line.flip(2)).item() == 0.0
    assert polyline_distance(line, line + 1.0).item() == pytest.approx(2.0)
