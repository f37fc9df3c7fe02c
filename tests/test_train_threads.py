"""The learner keeps ``torch_threads`` for every update, the last one included (closing the
collector's batched env at the end of collection raises torch's thread count)."""

import torch

from optionrl.apps.train import compose_config, run
from optionrl.train.trainer import Trainer


def test_every_update_runs_with_torch_threads(monkeypatch, tmp_path):
    learn, seen = Trainer.learn, []

    def counting_learn(self, batch):
        out = learn(self, batch)
        seen.append(torch.get_num_threads())
        return out

    monkeypatch.setattr(Trainer, "learn", counting_learn)
    before = torch.get_num_threads()
    try:
        cfg = compose_config(
            [
                "experiment=pendulum_ppoc",
                "total_frames=1024",
                "collector.frames_per_batch=256",
                "eval.every=0",
                "torch_threads=1",
                "progress_bar=false",
                f"run_dir={tmp_path}",
            ]
        )
        run(cfg)
    finally:
        torch.set_num_threads(before)
    assert seen == [1, 1, 1, 1]
