"""Per-snake domain randomisation of the soft snake's MuJoCo model (paper Sec. VI, Table II).

Each physical episode of each snake draws every Table II parameter uniformly from its range and
writes it into that snake's own ``MjModel`` (``SnakeSim.models[i]``), always relative to the
nominal model (never cumulative):

- ground friction -> sliding friction of the floor geom (the floor has contact priority, so it is
  the wheel-ground friction; DESIGN.md §5);
- wheel friction C_rr -> each wheel hinge's Coulomb friction loss C_rr * N * r_wheel with
  N = M g / n_wheels the static load of the (randomised) total mass M, exactly as
  :func:`optionrl_envs.snake.model.build_mjcf` builds it;
- rigid-module, head and tail masses -> ``body_mass`` of the module shells, with ``body_inertia``
  scaled by the same ratio (same geometry, uniform density: inertia is proportional to mass);
- max link pressure lambda -> the chamber actuators' gain. The simulator writes the pressure
  command ``lambda_nom |psi|`` with the shared nominal ``SnakeConfig.max_pressure`` for every snake
  and has no per-snake lambda, so the gain becomes ``torque_per_psi * lambda_i / lambda_nom``.
  The pressure filter is linear, so the bending torque is exactly that of a snake whose chambers
  reach lambda_i; the *reported* chamber pressures stay on the nominal scale;
- gravity angle alpha -> ``opt.gravity = g [sin(alpha) cos(phi), sin(alpha) sin(phi), -cos(alpha)]``
  with the tilt direction phi ~ U(0, 2 pi) (the table gives the angle only).

Derived constants (subtree masses, inverse weights) are recomputed with ``mj_setConst``; the
snake's state (qpos, qvel, act, ctrl) is kept.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import mujoco
import numpy as np

from optionrl_envs.snake.config import TABLE_II, SnakeConfig
from optionrl_envs.snake.model import GRAVITY

#: Table II of the paper: parameter -> (low, high); the physical ranges are the snake config's.
PAPER_RANGES: dict[str, tuple[float, float]] = {**TABLE_II, "gravity_angle": (-0.001, 0.001)}
PARAMETERS = tuple(PAPER_RANGES)


@dataclass(frozen=True)
class DomainRandomizationConfig:
    """Which ranges to sample and whether to randomise at all.

    Attributes:
        enabled: False leaves every snake on the nominal model.
        ranges: parameter -> (low, high); missing parameters stay nominal. Keys must be among
            :data:`PARAMETERS`; defaults to the paper's Table II.
    """

    enabled: bool = True
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=lambda: dict(PAPER_RANGES))

    def __post_init__(self) -> None:
        unknown = set(self.ranges) - set(PARAMETERS)
        if unknown:
            raise ValueError(
                f"unknown domain randomisation parameters {sorted(unknown)}; "
                f"choose from {list(PARAMETERS)}"
            )
        clean = {}
        for name, bounds in self.ranges.items():
            low, high = (float(b) for b in bounds)
            if not low <= high:
                raise ValueError(f"range of {name} must have low <= high, got [{low}, {high}]")
            if name != "gravity_angle" and low < 0:
                raise ValueError(f"range of {name} must be >= 0, got [{low}, {high}]")
            clean[name] = (low, high)
        object.__setattr__(self, "ranges", clean)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | None) -> DomainRandomizationConfig:
        """From a mapping ``{enabled: bool, ranges: {name: [low, high]}}`` (None = disabled)."""
        if cfg is None:
            return cls(enabled=False)
        cfg = dict(cfg)
        allowed = {f.name for f in fields(cls)}
        if set(cfg) - allowed:
            raise ValueError(
                f"domain randomisation config has unknown keys {sorted(set(cfg) - allowed)}; "
                f"expected {sorted(allowed)}"
            )
        ranges = cfg.get("ranges")
        if ranges is None:
            ranges = PAPER_RANGES
        return cls(
            enabled=bool(cfg.get("enabled", True)),
            ranges={name: tuple(bounds) for name, bounds in ranges.items()},
        )


class DomainRandomizer:
    """Samples Table II parameters per snake and writes them into that snake's ``MjModel``.

    Args:
        snake_config: the nominal snake (its values are the "nominal" parameters).
        config: ranges and the on/off switch.
        model: one compiled nominal model, used to find geom/body/dof/actuator ids.
    """

    def __init__(
        self, snake_config: SnakeConfig, config: DomainRandomizationConfig, model: mujoco.MjModel
    ) -> None:
        self.snake_config = snake_config
        self.config = config
        c = snake_config
        self._floor = model.geom("floor").id
        self._head = model.body("head").id
        self._tail = model.body("tail").id
        self._modules = np.array([model.body(f"module{i}").id for i in range(1, c.n_links)])
        wheels = [j for j in range(model.njnt) if "_wheel_" in model.joint(j).name]
        self._wheel_dofs = model.jnt_dofadr[wheels]
        chambers = [f"{ch}{i}" for i in range(1, c.n_links + 1) for ch in ("extensor", "flexor")]
        self._chambers = np.array([model.actuator(a).id for a in chambers])
        self._nominal_inertia = model.body_inertia.copy()
        self._nominal_mass = model.body_mass.copy()

    def nominal(self) -> dict[str, float]:
        """The nominal value of every parameter (gravity: no tilt)."""
        c = self.snake_config
        values = {name: float(getattr(c, name)) for name in PARAMETERS if name != "gravity_angle"}
        return values | {"gravity_angle": 0.0, "gravity_direction": 0.0}

    def sample(self, rng: np.random.Generator) -> dict[str, float]:
        """One snake's parameters: uniform in each configured range, nominal elsewhere
        (all nominal when disabled)."""
        values = self.nominal()
        if not self.config.enabled:
            return values
        for name, (low, high) in self.config.ranges.items():
            values[name] = float(rng.uniform(low, high))
        values["gravity_direction"] = float(rng.uniform(0.0, 2 * np.pi))
        return values

    def apply(
        self, model: mujoco.MjModel, data: mujoco.MjData, values: Mapping[str, float]
    ) -> None:
        """Write ``values`` (as from :meth:`sample`) into ``model`` and refresh ``data``."""
        c = self.snake_config
        model.geom_friction[self._floor, 0] = values["ground_friction"]
        masses = {self._head: values["head_mass"], self._tail: values["tail_mass"]}
        masses |= dict.fromkeys(self._modules.tolist(), values["module_mass"])
        for body, mass in masses.items():
            model.body_mass[body] = mass
            model.body_inertia[body] = self._nominal_inertia[body] * (
                mass / self._nominal_mass[body]
            )
        load = model.body_mass.sum() * GRAVITY / len(self._wheel_dofs)
        model.dof_frictionloss[self._wheel_dofs] = values["wheel_friction"] * load * c.wheel_radius
        gain = c.torque_per_psi * values["max_pressure"] / c.max_pressure
        model.actuator_gainprm[self._chambers, 0] = gain
        alpha, phi = values["gravity_angle"], values["gravity_direction"]
        model.opt.gravity[:] = GRAVITY * np.array(
            [np.sin(alpha) * np.cos(phi), np.sin(alpha) * np.sin(phi), -np.cos(alpha)]
        )
        state = (data.qpos.copy(), data.qvel.copy(), data.act.copy(), data.ctrl.copy())
        mujoco.mj_setConst(model, data)  # uses data as scratch (overwrites qpos): restore it
        data.qpos[:], data.qvel[:], data.act[:], data.ctrl[:] = state
        mujoco.mj_forward(model, data)
