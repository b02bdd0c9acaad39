import pytest
import torch

from cogad.trajectory_planner.heads import MotionHead, TrajectoryHead
from cogad.trajectory_planner.interaction import CrossTaskInteraction
from cogad.trajectory_planner.wta import winner_takes_all


@pytest.mark.parametrize("mode_sharing, instance_interaction, bidirectional",
                         [(True, True, True), (False, True, True), (True, False, True), (True, True, False)])
def test_interaction_and_heads_contract(mode_sharing, instance_interaction, bidirectional):
    torch.manual_seed(0)
    dim, intents, modes, agents, steps = 32, 5, 6, 4, 6
    inter = CrossTaskInteraction(dim, 4, modes, modes, mode_sharing, instance_interaction, bidirectional)
    traj_head, mot_head = TrajectoryHead(dim, steps), MotionHead(dim, steps)
    ego, agt, mp = torch.randn(2, intents, dim), torch.randn(2, agents, dim), torch.randn(2, 7, dim)
    out = inter(ego, agt, mp)
    assert out.ego.shape == (2, intents, modes, dim) and out.motion.shape == (2, agents, modes, dim)
    anchors = torch.randn(intents, steps, 2)
    trajs, mode_logits = traj_head(out.ego, anchors)
    futures, mot_logits = mot_head(out.motion, torch.randn(2, agents, 2))
    assert trajs.shape == (2, intents, modes, steps, 2) and mode_logits.shape == (2, intents, modes)
    assert futures.shape == (2, agents, modes, steps, 2) and mot_logits.shape == (2, agents, modes)
    target = torch.randn(2, steps, 2)
    reg, cls, _ = winner_takes_all(trajs[:, 0], mode_logits[:, 0], target)
    mreg, mcls, _ = winner_takes_all(futures.flatten(0, 1), mot_logits.flatten(0, 1), torch.randn(2 * agents, steps, 2))
    loss = reg + cls + 0.2 * (mreg + mcls)
    assert torch.isfinite(loss)
    loss.backward()
    missing = [n for n, p in [*inter.named_parameters(), *traj_head.named_parameters(), *mot_head.named_parameters()]
               if p.grad is None or p.grad.abs().sum() == 0]
    assert not missing, missing


def test_one_way_interaction_keeps_motion_blind_to_the_ego():
    torch.manual_seed(0)
    inter = CrossTaskInteraction(32, 4, 3, 3, bidirectional=False).eval()
    ego, agt, mp = torch.randn(1, 2, 32), torch.randn(1, 3, 32), torch.randn(1, 4, 32)
    other_ego = torch.randn(1, 2, 32) * 3  # a random change (a constant shift would vanish in LayerNorm)
    a = inter(ego, agt, mp).motion
    b = inter(other_ego, agt, mp).motion
    assert torch.allclose(a, b, atol=1e-5)  # changing the ego does not change the agents' motion
    both = CrossTaskInteraction(32, 4, 3, 3, bidirectional=True).eval()
    assert not torch.allclose(both(ego, agt, mp).motion, both(other_ego, agt, mp).motion, atol=1e-3)


def test_shared_modes_are_one_table():
    inter = CrossTaskInteraction(16, 2, 6, 6, mode_sharing=True)
    assert inter.motion_mode_embeddings is None
    assert CrossTaskInteraction(16, 2, 6, 6, mode_sharing=False).motion_mode_embeddings.shape == (6, 16)


def test_a_single_ego_mode_keeps_every_motion_mode():
    torch.manual_seed(0)
    inter = CrossTaskInteraction(16, 2, 1, 6)
    out = inter(torch.randn(2, 3, 16), torch.randn(2, 4, 16), torch.randn(2, 5, 16))
    assert out.ego.shape == (2, 3, 1, 16) and out.motion.shape == (2, 4, 6, 16)
    with pytest.raises(ValueError, match="ego_modes <= motion_modes"):
        CrossTaskInteraction(16, 2, 7, 6)


def test_trajectory_head_is_anchor_plus_offset():
    head = TrajectoryHead(8, 6)
    for p in head.offset[-1].parameters():
        torch.nn.init.zeros_(p)
    anchors = torch.randn(3, 6, 2)
    trajs, _ = head(torch.randn(2, 3, 4, 8), anchors)
    assert torch.allclose(trajs, anchors[None, :, None].expand_as(trajs))
