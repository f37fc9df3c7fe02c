"""The learner: advantages on a batch, then epochs of shuffled minibatch updates.

One update of a minibatch: the loss's terms (every ``loss_*`` entry summed,
:func:`loss_total`), their gradient, the gradient norm clipped to ``max_grad_norm``, one step of
the optimiser. An update whose gradient norm is not finite is dropped before it reaches the
weights or the optimiser's moments. ``compile=true`` runs the loss and its backward pass under
``torch.compile`` (:func:`~optionrl.train.settings.enable_compile`).
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable

import torch
from tensordict import TensorDictBase

from optionrl.train.algorithm import Algorithm
from optionrl.train.settings import TrainSettings, enable_compile

log = logging.getLogger(__name__)


def loss_total(loss_td: TensorDictBase) -> torch.Tensor:
    """Sum of every ``loss_*`` entry (the contract's convention)."""
    return sum(v for k, v in loss_td.items() if k.startswith("loss_"))


class Learner:
    """Owns the optimiser of one run and turns a collected batch into updates.

    The optimiser is ``settings.optimizer``'s (:class:`~optionrl.train.settings.OptimizerSettings`:
    Adam by default) over ``algorithm.param_groups``, each group at its own learning rate.
    """

    def __init__(self, algorithm: Algorithm, settings: TrainSettings) -> None:
        self.algorithm, self.settings = algorithm, settings
        self.optimizer = settings.optimizer.build(algorithm.param_groups)

    def learn(self, batch: TensorDictBase) -> dict[str, float]:
        """Advantages on the batch, then ``epochs`` passes of shuffled minibatches; the mean
        of each scalar loss term over the updates, the skipped updates and the advantage's
        seconds."""
        s = self.settings
        if s.torch_threads is not None and torch.get_num_threads() != s.torch_threads:
            torch.set_num_threads(s.torch_threads)
        started = time.monotonic()
        with torch.no_grad():
            self.algorithm.advantage(batch)
        advantage_s = time.monotonic() - started
        flat = batch.reshape(-1)
        size = s.minibatch_size or flat.numel()
        params = [p for g in self.optimizer.param_groups for p in g["params"]]
        sums: dict[str, float] = {}
        steps = skipped = 0
        for _ in range(s.epochs):
            for index in torch.randperm(flat.numel()).split(size):
                self.optimizer.zero_grad(set_to_none=True)
                loss_td = self._minibatch_step(flat[index])
                max_norm = s.max_grad_norm if s.max_grad_norm is not None else float("inf")
                grad_norm = torch.nn.utils.clip_grad_norm_(params, max_norm)
                if not torch.isfinite(grad_norm):
                    # a NaN/Inf loss or gradient (e.g. from a diverged simulation) must never
                    # reach the weights or the optimiser's state: drop this minibatch's update
                    skipped += 1
                    continue
                self.optimizer.step()
                for key, value in loss_td.items():
                    if value.numel() == 1:
                        sums[key] = sums.get(key, 0.0) + value.detach().item()
                steps += 1
        if skipped:
            log.warning("skipped %d minibatch updates with a non-finite loss or gradient", skipped)
        metrics = {f"train/{k}": v / steps for k, v in sums.items()} if steps else {}
        return metrics | {"train/skipped_updates": float(skipped), "time/advantage_s": advantage_s}

    def _backward(self, minibatch: TensorDictBase) -> TensorDictBase:
        """The minibatch's loss terms, with the gradient of their total accumulated."""
        loss_td = self.algorithm.loss(minibatch)
        loss_total(loss_td).backward()
        return loss_td.detach()

    @functools.cached_property
    def _minibatch_step(self) -> Callable[[TensorDictBase], TensorDictBase]:
        """:meth:`_backward`, compiled with ``settings.compile`` (built on first use)."""
        if not self.settings.compile:
            return self._backward
        enable_compile()
        return torch.compile(self._backward)
