import pytest
import torch

from cogad.intent_planner.sampling import InferenceMode, select_plan


def _scene():
    intent_logits = torch.log(torch.tensor([[0.6, 0.3, 0.1]]))
    mode_logits = torch.log(torch.tensor([[[0.7, 0.2, 0.1], [0.1, 0.1, 0.8], [0.3, 0.3, 0.4]]]))
    traj = torch.arange(3 * 3, dtype=torch.float32).reshape(1, 3, 3, 1, 1).expand(1, 3, 3, 2, 2).clone()
    return intent_logits, mode_logits, traj


def test_deterministic_takes_the_argmax_at_both_levels():
    i, m, t = select_plan(*_scene(), mode="deterministic")
    assert (i.item(), m.item()) == (0, 0) and t[0, 0, 0].item() == 0.0


def _frequencies(mode, n=6000, temperature=1.0):
    intent_logits, mode_logits, traj = _scene()
    gen = torch.Generator().manual_seed(1234)
    b = n
    il, ml, tr = intent_logits.expand(b, 3), mode_logits.expand(b, 3, 3), traj.expand(b, 3, 3, 2, 2)
    i, m, _ = select_plan(il, ml, tr, mode=mode, temperature=temperature, generator=gen)
    return i, m


def _chi2_ok(counts, probs, n):
    expected = probs * n
    chi2 = ((counts - expected) ** 2 / expected).sum().item()
    return chi2 < 13.8  # p = 0.001 for 2 degrees of freedom


@pytest.mark.parametrize("mode", ["intent-sampling", "dual-sampling"])
def test_intent_sampling_follows_intent_probabilities(mode):
    i, m = _frequencies(mode)
    assert _chi2_ok(torch.bincount(i, minlength=3).float(), torch.tensor([0.6, 0.3, 0.1]), len(i))
    if mode == "intent-sampling":  # the most likely mode of the drawn intent
        assert torch.equal(m, torch.tensor([0, 2, 2])[i])


def test_trajectory_sampling_follows_mode_probabilities_of_top_intent():
    i, m = _frequencies("trajectory-sampling")
    assert torch.all(i == 0)
    assert _chi2_ok(torch.bincount(m, minlength=3).float(), torch.tensor([0.7, 0.2, 0.1]), len(m))


def test_dual_sampling_mode_given_intent():
    i, m = _frequencies("dual-sampling")
    sel = m[i == 1]
    assert _chi2_ok(torch.bincount(sel, minlength=3).float(), torch.tensor([0.1, 0.1, 0.8]), len(sel))


def test_temperature_sharpens_and_bad_temperature_is_refused():
    i, _ = _frequencies("intent-sampling", temperature=0.2)
    assert (i == 0).float().mean() > 0.9
    with pytest.raises(ValueError, match="temperature"):
        _frequencies("intent-sampling", temperature=0.0)
    with pytest.raises(ValueError):
        select_plan(*_scene(), mode="greedy")
    assert InferenceMode("dual-sampling") is InferenceMode.DUAL_SAMPLING
