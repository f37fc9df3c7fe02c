"""A non-finite loss or gradient never reaches the weights or the optimiser state."""

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from optionrl.stages import Stage, StageSchedule
from optionrl.train.algorithm import Algorithm
from optionrl.train.settings import TrainSettings
from optionrl.train.trainer import Trainer


class PoisonedLoss(nn.Module):
    """loss = sum(w * x); rows whose x is NaN poison the minibatch that holds them."""

    def __init__(self, weight: nn.Parameter) -> None:
        super().__init__()
        self.weight = weight

    def forward(self, td: TensorDict) -> TensorDict:
        return TensorDict({"loss_objective": (self.weight * td["x"]).sum()}, batch_size=[])


@pytest.mark.parametrize("max_grad_norm", [None, 1.0])
def test_nonfinite_minibatches_are_skipped(tmp_path, max_grad_norm):
    weight = nn.Parameter(torch.ones(3))
    model = nn.ParameterList([weight])
    algorithm = Algorithm(
        name="toy",
        policy=nn.Identity(),
        model=model,
        loss=PoisonedLoss(weight),
        advantage=lambda td: td,
        param_groups=[{"params": [weight], "lr": 0.1}],
    )
    settings = TrainSettings(
        total_frames=8,
        frames_per_batch=8,
        epochs=1,
        minibatch_size=1,
        max_grad_norm=max_grad_norm,
        progress_bar=False,
    )
    trainer = Trainer(None, algorithm, StageSchedule([Stage("only")]), settings, run_dir=tmp_path)
    x = torch.ones(8, 3)
    x[2, 1] = float("nan")
    x[5, 0] = float("inf")
    metrics = trainer.learn(TensorDict({"x": x}, batch_size=[8]))
    assert metrics["train/skipped_updates"] == 2.0
    assert torch.isfinite(weight).all()
    state = trainer.optimizer.state[weight]
    assert all(torch.isfinite(v).all() for v in state.values() if torch.is_tensor(v))
    assert state["step"].item() == 6  # the six finite minibatches were applied
    assert weight.detach().lt(1.0).all()  # and they did move the weights
