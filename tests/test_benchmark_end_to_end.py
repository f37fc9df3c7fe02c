"""The end-to-end benchmark's parts: the plain-torch floor's equations against independent
references, the clock arithmetic by hand, and (slow) a smoke run of the script."""

import json

import numpy as np
import pytest
import torch
from torchrl.modules import TanhNormal

from benchmarks import end_to_end, plain_ppo


def test_squashed_gaussian_log_prob_matches_torchrl_tanh_normal():
    torch.manual_seed(0)
    low, high = np.array([-1.0, -2.0, 0.0]), np.array([1.0, 0.5, 3.0])
    actor = plain_ppo.SquashedGaussianActor(5, low, high)
    loc, scale = actor.params(torch.randn(7, 5))
    u = loc + scale * torch.randn_like(loc)
    reference = TanhNormal(loc, scale, low=torch.tensor(low), high=torch.tensor(high))
    action = actor.action(u)
    # TorchRL inverts the action to u: a wrong squashing map would not give the same density
    expected = reference.log_prob(action.to(torch.float64)).to(torch.float32)
    assert torch.allclose(actor.log_prob(loc, scale, u), expected, atol=1e-4)


def test_scale_mapping_gives_one_at_zero():
    actor = plain_ppo.SquashedGaussianActor(2, np.array([-1.0]), np.array([1.0]))
    for layer in actor.net:
        if isinstance(layer, torch.nn.Linear):
            torch.nn.init.zeros_(layer.weight)
            torch.nn.init.zeros_(layer.bias)
    _, scale = actor.params(torch.zeros(1, 2))
    assert torch.allclose(scale, torch.ones(1, 1))


def test_advantages_by_hand():
    # three steps, the episode ends (terminated) after the second
    rewards = torch.tensor([1.0, 2.0, 3.0])
    values = torch.tensor([0.5, 1.0, 2.0])
    next_values = torch.tensor([1.0, 0.0, 4.0])  # 0 where terminated
    dones = torch.tensor([0.0, 1.0, 0.0])
    g, lam = plain_ppo.GAMMA, plain_ppo.LAMBDA
    d0 = 1.0 + g * 1.0 - 0.5
    d1 = 2.0 + g * 0.0 - 1.0
    d2 = 3.0 + g * 4.0 - 2.0
    expected = torch.tensor([d0 + g * lam * d1, d1, d2])
    assert torch.allclose(plain_ppo.advantages(rewards, values, next_values, dones), expected)


def test_steady_clocks_leave_out_the_first_batch():
    batches = [
        {"collect_s": 9.0, "advantage_s": 9.0, "learn_s": 9.0},
        {"collect_s": 2.0, "advantage_s": 0.5, "learn_s": 2.0},
        {"collect_s": 2.0, "advantage_s": 0.5, "learn_s": 2.0},
    ]
    result = end_to_end.steady_clocks(batches, 100)
    assert result["fps"] == pytest.approx(200 / 8.0)
    assert result["split"] == pytest.approx({"collect": 0.5, "advantage": 0.125, "learn": 0.375})


def test_overrides_name_the_preset_and_compile():
    assert end_to_end.experiment_overrides("halfcheetah", "ppoc_compiled")[:2] == [
        "experiment=mujoco_ppoc",
        "env.factory.env_name=HalfCheetah-v5",
    ]
    assert "compile=true" in end_to_end.experiment_overrides("halfcheetah", "ppoc_compiled")
    assert "compile=true" not in end_to_end.experiment_overrides("snake", "ppo")
    assert end_to_end.experiment_overrides("snake", "ppo")[:2] == [
        "experiment=snake_ppo",
        "env.num_envs=8",
    ]


@pytest.mark.slow
def test_quick_run_prints_one_json_line_per_task(capsys):
    end_to_end.main(["--quick", "--json", "--task", "halfcheetah"])
    lines = capsys.readouterr().out.strip().splitlines()
    result = json.loads(lines[-1])
    assert result["task"] == "halfcheetah"
    assert result["plain_torch_fps"] > 0 and result["ppo_fps"] > 0
    assert result["ratios"]["ppo_vs_plain_torch"] == pytest.approx(
        result["ppo_fps"] / result["plain_torch_fps"], abs=1e-2
    )
    for split in result["split"].values():
        assert sum(split.values()) == pytest.approx(1.0, abs=1e-2)
    assert all(v > 100 for v in result["peak_rss_mb"].values())
