import pytest
import torch

from cogad.intent_planner.ego_planner import IntentHead, IntentPlanner, intent_grounding_loss


@pytest.mark.parametrize("intent_uncertainty, bev_interaction", [(True, True), (False, True), (True, False)])
def test_intent_planner_contract(intent_uncertainty, bev_interaction):
    torch.manual_seed(0)
    planner = IntentPlanner(32, 4, 1, num_intents=7, steps=6, intent_uncertainty=intent_uncertainty,
                            bev_interaction=bev_interaction)
    tokens = torch.randn(3, 20, 32, requires_grad=True)
    head = IntentHead(32, intent_uncertainty)
    out = planner(tokens, torch.tensor([0, 1, 2]))
    intents = 7 if intent_uncertainty else 1
    logits = head(out.ego_instances[:, :, None].expand(-1, -1, 4, -1))  # 4 modes per intent
    assert out.ego_instances.shape == (3, intents, 32) and logits.shape == (3, intents)
    assert out.anchors.shape == (intents, 6, 2)
    futures = torch.randn(3, 6, 2) * 10
    kloss, labels = planner.anchors.kmeans_loss(futures)
    loss = kloss + out.ego_instances.pow(2).mean()
    if intent_uncertainty:
        loss = loss + intent_grounding_loss(logits, labels)
    assert torch.isfinite(loss)
    loss.backward()
    missing = [n for module in (planner, head) for n, p in module.named_parameters() if p.grad is None]
    assert not missing, missing
    if intent_uncertainty:  # every anchor gets its own query
        assert not torch.allclose(out.ego_instances[:, 0], out.ego_instances[:, 1])


def test_command_changes_the_ego_query():
    torch.manual_seed(0)
    planner = IntentPlanner(32, 4, 1, num_intents=5, steps=6).eval()
    tokens = torch.randn(1, 10, 32).expand(3, -1, -1)
    out = planner(tokens, torch.tensor([0, 1, 2]))
    assert not torch.allclose(out.ego_instances[0], out.ego_instances[1])


def test_the_intent_head_scores_each_anchor_from_its_best_mode():
    torch.manual_seed(0)
    head = IntentHead(16)
    instances = torch.randn(2, 5, 3, 16)
    logits = head(instances)
    assert logits.shape == (2, 5)
    # the same instances in another anchor order give the same scores in that order
    order = torch.tensor([4, 2, 0, 1, 3])
    assert torch.allclose(head(instances[:, order]), logits[:, order])
    # the max-pool over modes: a mode that is never the maximum does not move the score
    lowered = instances.clone()
    lowered[:, :, 0] = instances.min(dim=2).values - 1.0
    assert torch.allclose(head(lowered), head(lowered.max(dim=2, keepdim=True).values))


def test_intent_grounding_loss_masks_invalid_rows():
    logits = torch.tensor([[10.0, 0.0], [0.0, 10.0]])
    assert intent_grounding_loss(logits, torch.tensor([0, 0]), torch.tensor([True, False])).item() < 1e-3
    assert intent_grounding_loss(logits, torch.tensor([0, 0]), torch.tensor([False, False])).item() == 0.0
