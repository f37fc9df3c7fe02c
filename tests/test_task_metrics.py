"""The logged task metrics, by hand: hook values averaged over their owners, batch entries
averaged over the batch, a name in both averaged over both (one rule for every backend)."""

import pytest
import torch
from tensordict import TensorDict

from optionrl.train.task_hooks import merge_task_metrics


def test_hook_values_and_batch_entries_by_hand():
    batch = TensorDict(
        {
            "next": {
                "task_level": torch.tensor([2.0, 2.0, 2.0, 2.0]),
                "task_passed": torch.tensor([0.0, 1.0, 1.0, 0.0]),
                "reward": torch.ones(4),  # not a task_* entry
            }
        },
        batch_size=[4],
    )
    hooks = {"task_level": [1.0, 3.0, 3.0], "task_goal": [5.0]}
    merged = merge_task_metrics(hooks, batch)
    assert merged == pytest.approx({"task_level": 2.25, "task_passed": 0.5, "task_goal": 5.0})
    assert hooks == {"task_level": [1.0, 3.0, 3.0], "task_goal": [5.0]}  # not modified
    assert merge_task_metrics(hooks) == pytest.approx({"task_level": 7 / 3, "task_goal": 5.0})
