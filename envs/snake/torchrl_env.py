"""TorchRL face of the soft snake: ``SnakeEnv(EnvBase)`` stepping B snakes on the shared core.

Action (Composite): ``"action"`` (B, n) the CPG action a in ``[-action_bound, action_bound]``
(default :data:`~optionrl_envs.snake.actuation.ACTION_BOUND` = 3; values outside are clipped;
decoded by paper eq. (decoder): u^e = sigmoid(a), u^f = 1 - u^e) and ``"kf"`` (B,) the frequency
ratio K_f in ``[kf_min, kf_max]`` (values outside are an error). Observations (float32): the
task's keys (default the simulator sensors: head position/velocity, heading, curvatures kappa,
CPG outputs psi, chamber pressures) and ``"diverged"`` (B, 1) bool. Every step converts the task's
:class:`~optionrl_envs.snake.task_protocol.TaskStep` to tensors: a snake whose simulation diverges
(:meth:`SnakeSim.end_step`, a warning is logged) gets ``diverged = done = terminated = True``,
reward 0 and its fresh state as observation (never NaN).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from optionrl_envs.cpg import MatsuokaParams
from optionrl_envs.snake.actuation import ACTION_BOUND, check_action_bound
from optionrl_envs.snake.config import SnakeConfig
from optionrl_envs.snake.simulator import SnakeSim, as_rows
from optionrl_envs.snake.task_protocol import DIVERGED, ForwardLocomotion, SnakeTask


class SnakeEnv(EnvBase):
    """B soft snakes driven by a vectorised Matsuoka CPG (paper Sec. II-III).

    Args:
        config: snake parameters (default :class:`SnakeConfig`).
        batch_size: number of snakes B.
        task: batched task hooks (default :class:`ForwardLocomotion`).
        cpg_params: Matsuoka parameters (default Table I).
        randomize_cpg: add seeded noise to the CPG state at every reset.
        models: optional per-snake ``MjModel`` list (e.g. domain randomisation); overrides
            ``batch_size``.
        n_threads: threads stepping the batch's physics (see :class:`SnakeSim`).
        action_bound: the CPG action a is declared and clipped to ``[-action_bound,
            action_bound]``.
        device: torch device of the output tensors.
    """

    def __init__(
        self,
        config: SnakeConfig | None = None,
        batch_size: int = 1,
        task: SnakeTask | None = None,
        cpg_params: MatsuokaParams | None = None,
        randomize_cpg: bool = False,
        models: Sequence[mujoco.MjModel] | None = None,
        n_threads: int = 1,
        action_bound: float = ACTION_BOUND,
        device: torch.device | str = "cpu",
    ) -> None:
        self.action_bound = check_action_bound(action_bound)
        config = config or SnakeConfig()
        sim = SnakeSim(
            config, batch_size, models=models, cpg_params=cpg_params, n_threads=n_threads
        )
        super().__init__(device=device, batch_size=torch.Size([sim.batch_size]))
        self.config = config
        self.sim = sim
        self.task = task if task is not None else ForwardLocomotion()
        self.randomize_cpg = randomize_cpg
        self._rng = np.random.default_rng()
        self._make_specs()

    def _make_specs(self) -> None:
        b, n = self.sim.batch_size, self.config.n_links
        obs = {
            key: Unbounded(shape=(b, *shape), dtype=torch.float32, device=self.device)
            for key, shape in self.task.observation_shapes(self.config).items()
        }
        obs["diverged"] = Categorical(2, shape=(b, 1), dtype=torch.bool, device=self.device)
        self.observation_spec = Composite(obs, shape=(b,), device=self.device)
        self.action_spec = Composite(
            action=Bounded(
                low=-self.action_bound,
                high=self.action_bound,
                shape=(b, n),
                dtype=torch.float32,
                device=self.device,
            ),
            kf=Bounded(
                low=self.config.kf_min,
                high=self.config.kf_max,
                shape=(b,),
                dtype=torch.float32,
                device=self.device,
            ),
            shape=(b,),
            device=self.device,
        )
        self.reward_spec = Unbounded(shape=(b, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, shape=(b, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag.clone(),
            terminated=flag.clone(),
            truncated=flag.clone(),
            shape=(b,),
            device=self.device,
        )

    def _rng_or_none(self) -> np.random.Generator | None:
        return self._rng if self.randomize_cpg else None

    @staticmethod
    def _flags(flags: np.ndarray) -> torch.Tensor:
        """(B,) bool -> (B, 1) bool tensor."""
        return torch.from_numpy(np.asarray(flags, dtype=bool)[:, None].copy())

    def _observation(
        self, observation: Mapping[str, np.ndarray], diverged: np.ndarray
    ) -> dict[str, torch.Tensor]:
        """The task's observation as float32 tensors plus the ``"diverged"`` flag."""
        out = {
            key: torch.from_numpy(np.asarray(value, dtype=np.float32))
            for key, value in observation.items()
        }
        out[DIVERGED] = self._flags(diverged)
        return out

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.sim.batch_size).cpu().numpy()
        rows = as_rows(mask, self.sim.batch_size)
        rng = self._rng_or_none()
        self.sim.reset(rows, rng)
        self.task.reset(self.sim, rows, rng)
        b = self.sim.batch_size
        out = self._observation(self.task.observe(self.sim), np.zeros(b, dtype=bool))
        false = torch.zeros(b, 1, dtype=torch.bool)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _actions(self, tensordict: TensorDictBase) -> tuple[np.ndarray, np.ndarray]:
        """``(a clipped to the action bound, K_f)`` from the action entries; ValueError naming a
        missing entry."""
        if tensordict.get("kf", None) is None:
            raise ValueError(
                "kf must be in the action tensordict (K_f of every snake), got no 'kf' entry; "
                "this env takes K_f as an action (built for options: each option writes its K_f "
                f"to 'kf'), so write K_f in [{self.config.kf_min}, {self.config.kf_max}] to "
                "'kf', or build the goal env with make_snake_goal_env(..., fixed_kf=<value>) to "
                "hold K_f fixed without a kf action."
            )
        if tensordict.get("action", None) is None:
            raise ValueError(
                "action must be in the action tensordict (the CPG action a), got no 'action' "
                f"entry; write a of shape ({self.sim.batch_size}, {self.config.n_links})."
            )
        action = tensordict.get("action").detach().cpu().numpy()
        bound = self.action_bound
        return np.clip(action, -bound, bound), tensordict.get("kf").detach().cpu().numpy()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action, kf = self._actions(tensordict)
        self.sim.step(action, kf)
        result = self.task.step(self.sim)
        out = self._observation(result.observation, result.events[DIVERGED])
        out.update(
            reward=torch.from_numpy(result.reward.astype(np.float32)[:, None]),
            done=self._flags(result.terminated | result.truncated),
            terminated=self._flags(result.terminated),
            truncated=self._flags(result.truncated),
        )
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        """Seed the env's own randomness (the CPG reset noise when ``randomize_cpg``)."""
        self._rng = np.random.default_rng(seed)
