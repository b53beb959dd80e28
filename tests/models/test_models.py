"""The networks: paper widths, action bounds, the PPO API, the fused module's wiring, seeding."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from sli.models import (
    ARCHS,
    FusedPolicy,
    InteractionConfig,
    InteractionNet,
    PlanningConfig,
    PlanningNet,
    arch_name,
    build_networks,
)
from sli.spec import SPEC_V1


def observations(batch: int, seed: int = 0, scale: float = 1.0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    return (
        torch.rand(batch, *SPEC_V1.sensor_shape[1:], generator=g),
        torch.randn(batch, *SPEC_V1.ped_shape[1:], generator=g) * scale,
        torch.randn(batch, SPEC_V1.goal_dim, generator=g) * scale,
    )


def layer_shapes(module: nn.Module) -> list[tuple[str, tuple[int, ...]]]:
    return [
        (type(m).__name__, tuple(m.weight.shape)) for m in module.modules() if hasattr(m, "weight")
    ]


def test_paper_planner_has_the_papers_widths():
    shapes = layer_shapes(PlanningNet(PlanningConfig.paper()))
    assert shapes == [
        ("Conv2d", (64, 4, 3, 3)),
        ("Conv2d", (128, 64, 3, 3)),
        ("Conv2d", (256, 128, 3, 3)),
        ("Linear", (512, 6 * 6 * 256)),  # 9216 -> 512
        ("Linear", (512, 512 + 5)),  # goal concatenated
        ("Linear", (512, 512)),
        ("Linear", (2, 512)),  # mean head
        ("Linear", (1, 512)),  # value head
    ]


def test_interaction_net_is_three_convs_then_fc_with_the_command():
    net = InteractionNet(InteractionConfig(conv_channels=(8, 16, 16), fc_width=64))
    assert layer_shapes(net) == [
        ("Conv2d", (8, 4, 3, 3)),  # the pedestrian map and each cell's distance
        ("Conv2d", (16, 8, 3, 3)),
        ("Conv2d", (16, 16, 3, 3)),
        ("Linear", (64, 6 * 6 * 16 + 2)),  # features + (v, ω)
        ("Linear", (2, 64)),
    ]
    distance = net.distance[0, 0]
    assert distance.shape == (48, 48)
    assert distance[23, 23] == distance[24, 24] == distance.min() < 0.03
    ahead = math.hypot(3.0 - 0.0625, 0.0625) / 3.0  # row 0 is 3 m ahead
    assert float(distance[0, 24]) == pytest.approx(ahead, abs=1e-6)


def test_compact_fused_model_is_small():
    planner, interaction = build_networks("compact", seed=0)
    params = [*planner.state_dict().values(), *interaction.state_dict().values()]
    assert sum(p.numel() * p.element_size() for p in params) < 2_000_000


@pytest.mark.parametrize("scale", [1.0, 1e4])
def test_mean_stays_within_action_bounds(scale):
    planner, _ = build_networks("compact", seed=1)
    with torch.no_grad():
        planner.mean_head.weight.mul_(50.0)  # a large gain drives the squashing into saturation
        mean, value = planner(*observations(64, scale=scale))
    assert mean.shape == (64, 2) and value.shape == (64,)
    v, w = mean[:, 0], mean[:, 1]
    assert torch.all((v >= SPEC_V1.v_min) & (v <= SPEC_V1.v_max))
    assert torch.all((w >= SPEC_V1.w_min) & (w <= SPEC_V1.w_max))
    assert torch.isfinite(value).all()


def test_distribution_log_prob_and_entropy_match_a_diagonal_gaussian():
    planner, _ = build_networks("compact", seed=2)
    obs = observations(8)
    actions = torch.tensor([[0.3, 0.1]]).expand(8, 2)
    log_prob, entropy, value = planner.evaluate_actions(*obs, actions)
    mean, value_direct = planner(*obs)
    std = planner.log_std.exp()
    manual = -((actions - mean) ** 2) / (2 * std**2) - std.log() - 0.5 * math.log(2 * math.pi)
    torch.testing.assert_close(log_prob, manual.sum(-1))
    torch.testing.assert_close(
        entropy, (0.5 + 0.5 * math.log(2 * math.pi) + std.log()).sum().expand(8)
    )
    torch.testing.assert_close(value, value_direct)
    dist, _ = planner.distribution(*obs)
    assert dist.sample().shape == (8, 2)


def test_ppo_loss_reaches_trunk_log_std_and_value_head():
    planner, _ = build_networks("compact", seed=3)
    obs = observations(4)
    log_prob, entropy, value = planner.evaluate_actions(*obs, torch.full((4, 2), 0.2))
    (-(log_prob.mean()) - 0.01 * entropy.mean() + value.pow(2).mean()).backward()
    for name in ("log_std", "convs.0.weight", "fc1.weight", "value_head.weight"):
        grad = planner.get_parameter(name).grad
        assert grad is not None and grad.abs().sum() > 0, name


def test_interaction_probability_depends_on_the_command():
    _, interaction = build_networks("compact", seed=4)
    with torch.no_grad():
        interaction.fc.weight[:, -2:].mul_(100.0)  # make the command matter visibly
        ped = observations(1)[1]
        stop = interaction.beep_probability(ped, torch.tensor([[0.0, 0.0]]))
        go = interaction.beep_probability(ped, torch.tensor([[0.6, 0.9]]))
        probs = torch.softmax(interaction(ped, torch.tensor([[0.0, 0.0]])), dim=1)
    assert stop.shape == (1, 1) and 0.0 < stop.item() < 1.0
    assert abs(stop.item() - go.item()) > 1e-3
    torch.testing.assert_close(stop, probs[:, 1:2])


def test_fused_policy_feeds_the_planners_action_into_the_interaction_head():
    planner, interaction = build_networks("compact", seed=5)
    fused = FusedPolicy(planner, interaction).eval()
    obs = observations(6)
    with torch.no_grad():
        action, beep = fused(*obs)
        expected_action = planner.action_mean(*obs)
        expected_beep = interaction.beep_probability(obs[1], expected_action)
        other_beep = interaction.beep_probability(obs[1], torch.zeros_like(expected_action))
    torch.testing.assert_close(action, expected_action)
    torch.testing.assert_close(beep, expected_beep)
    assert action.shape == (6, 2) and beep.shape == (6, 1)
    assert not torch.equal(beep, other_beep)


def test_same_seed_same_weights_and_global_rng_untouched():
    torch.manual_seed(123)
    before = torch.rand(3)
    torch.manual_seed(123)
    a = build_networks("compact", seed=7)
    b = build_networks("compact", seed=7)
    c = build_networks("compact", seed=8)
    assert torch.equal(torch.rand(3), before)  # building did not consume the caller's RNG
    for net_a, net_b, net_c in zip(a, b, c, strict=True):
        sa, sb, sc = net_a.state_dict(), net_b.state_dict(), net_c.state_dict()
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
        assert not all(torch.equal(sa[k], sc[k]) for k in sa)


def test_configs_round_trip_and_reject_bad_dicts():
    for planning, interaction in ARCHS.values():
        assert PlanningConfig.from_dict(planning.to_dict()) == planning
        assert InteractionConfig.from_dict(interaction.to_dict()) == interaction
        assert arch_name(planning, interaction) in ARCHS
    good = PlanningConfig.compact().to_dict()
    assert arch_name(PlanningConfig(fc_widths=(8, 8, 8)), InteractionConfig()) == "custom"
    for bad, message in (
        ({k: v for k, v in good.items() if k != "fc_widths"}, "lacks fc_widths"),
        ({**good, "extra": 1}, "unknown keys extra"),
        ({**good, "conv_channels": [16, 32]}, "three entries"),
        ({**good, "conv_channels": [16, "x", 32]}, "conv_channels"),
        ({**good, "fc_widths": [0, 8, 8]}, "positive"),
        ({**good, "log_std_init": "big"}, "log_std_init"),
        ("not a dict", "must be a dict"),
    ):
        with pytest.raises(ValueError, match=message):
            PlanningConfig.from_dict(bad)
