import torch

from cogad.trajectory_planner.wta import average_displacement, winner_takes_all


def test_wta_picks_the_nearest_mode_and_only_regresses_it():
    gen = torch.Generator().manual_seed(0)
    target = torch.randn(8, 6, 2, generator=gen) * 5
    modes = target[:, None].repeat(1, 6, 1, 1) + torch.randn(8, 6, 6, 2, generator=gen) * 3
    nearest = torch.randint(0, 6, (8,), generator=gen)
    modes[torch.arange(8), nearest] = target + 0.01
    modes.requires_grad_(True)
    logits = torch.zeros(8, 6, requires_grad=True)
    reg, cls, winner = winner_takes_all(modes, logits, target)
    assert torch.equal(winner, nearest)
    reg.backward()
    grad_norm = modes.grad.flatten(2).norm(dim=-1)  # (8, 6)
    assert torch.all(grad_norm[torch.arange(8), nearest] > 0)
    grad_norm[torch.arange(8), nearest] = 0
    assert torch.all(grad_norm == 0)


def test_wta_classification_prefers_winner_and_masks():
    target = torch.zeros(1, 4, 2)
    modes = torch.stack([torch.ones(4, 2) * 5, torch.zeros(4, 2), torch.ones(4, 2) * 9])[None]
    good = torch.tensor([[0.0, 10.0, 0.0]])
    bad = torch.tensor([[10.0, 0.0, 0.0]])
    assert winner_takes_all(modes, good, target)[1] < winner_takes_all(modes, bad, target)[1]
    # with only the first step valid, the error at masked steps is ignored
    modes2 = modes.clone()
    modes2[0, 0, 1:] = 100.0
    modes2[0, 0, 0] = 0.0
    mask = torch.tensor([[True, False, False, False]])
    assert average_displacement(modes2, target, mask)[0, 0] == 0.0
    reg, cls, _ = winner_takes_all(modes, good, target, torch.zeros(1, 4, dtype=torch.bool))
    assert reg.item() == 0.0 and cls.item() == 0.0
