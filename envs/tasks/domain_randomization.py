"""Per-snake domain randomisation of the soft snake's MuJoCo model (paper Sec. VI, Table II).

Each physical episode of each snake draws every Table II parameter uniformly from its range and
writes it into that snake's own ``MjModel`` (``SnakeSim.models[i]``), always relative to the
nominal model (never cumulative):

- ground friction -> sliding friction of the floor geom (the floor has contact priority, so it is
  the wheel-ground friction; docs/design.md §5);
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
snake's state (qpos, qvel, act, ctrl) is kept. :meth:`DomainRandomizer.hold` pins the draws to
given values (held-out physics, paper Sec. VI) and :meth:`DomainRandomizer.read_back` reads the
written values back from a model.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from typing import Any

import mujoco
import numpy as np

from optionrl_envs.checks import check_number
from optionrl_envs.snake.config import TABLE_II, SnakeConfig
from optionrl_envs.snake.model import GRAVITY

#: Table II of the paper: parameter -> (low, high); the physical ranges are the snake config's.
PAPER_RANGES: dict[str, tuple[float, float]] = {**TABLE_II, "gravity_angle": (-0.001, 0.001)}
PARAMETERS = tuple(PAPER_RANGES)

#: Largest gravity tilt |alpha| (rad) a range may reach. At pi/2 gravity lies in the floor's
#: plane and beyond it pulls the snake off the floor (cos(alpha) <= 0): the model is no longer
#: a snake on a tilted floor. Degrees given where radians are meant (e.g. [-5, 5]) land beyond.
MAX_GRAVITY_ANGLE = np.pi / 2

_POSITIVE = {"low": 0.0, "low_open": True}
#: Physical domain of every parameter's draws (:func:`~optionrl_envs.checks.check_number`
#: bounds): masses, ground friction and lambda > 0, the wheels' rolling resistance C_rr >= 0
#: (as :class:`SnakeConfig` accepts them), ``|gravity_angle| < MAX_GRAVITY_ANGLE``.
DOMAINS: dict[str, dict[str, Any]] = dict.fromkeys(TABLE_II, _POSITIVE) | {
    "wheel_friction": {"low": 0.0},
    "gravity_angle": {
        "low": -MAX_GRAVITY_ANGLE,
        "high": MAX_GRAVITY_ANGLE,
        "low_open": True,
        "high_open": True,
    },
}

#: How every parameter is given, as in :class:`SnakeConfig` (gravity: the tilt angle alpha).
UNITS = {
    "ground_friction": "as a sliding friction coefficient > 0",
    "wheel_friction": "as a rolling-resistance coefficient C_rr >= 0",
    "module_mass": "in kg",
    "tail_mass": "in kg",
    "head_mass": "in kg",
    "max_pressure": "in psi",
    "gravity_angle": "in radians, |alpha| < pi/2 (the floor stays below the snake)",
}


def check_range(name: str, bounds: Any) -> tuple[float, float]:
    """``(low, high)`` of parameter ``name`` as floats: a pair of finite numbers inside the
    parameter's physical domain (:data:`DOMAINS`) with ``low <= high``; else ValueError naming
    ``domain_randomization.ranges.<name>``."""
    key = f"domain_randomization.ranges.{name}"
    example = list(PAPER_RANGES[name])
    try:
        low, high = bounds
    except (TypeError, ValueError):
        raise ValueError(
            f"{key} must be a [low, high] pair of numbers, got {bounds!r}; write e.g. "
            f"{name}: {example} (a fixed value v is [v, v])"
        ) from None
    fix = f"give {name} {UNITS[name]} (paper Table II: {example})"
    low = check_number(f"{key} low", low, fix, **DOMAINS[name])
    high = check_number(f"{key} high", high, fix, **DOMAINS[name])
    if not low <= high:
        raise ValueError(f"{key} must have low <= high, got [{low}, {high}]; swap the bounds")
    return low, high


@dataclass(frozen=True)
class DomainRandomizationConfig:
    """Which ranges to sample and whether to randomise at all.

    Attributes:
        enabled: False leaves every snake on the nominal model.
        ranges: parameter -> (low, high); missing parameters stay nominal. Keys must be among
            :data:`PARAMETERS`, bounds inside :data:`DOMAINS` (:func:`check_range`); defaults to
            the paper's Table II.
    """

    enabled: bool = True
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=lambda: dict(PAPER_RANGES))

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool | np.bool_):
            raise ValueError(
                f"domain_randomization.enabled must be true or false, got {self.enabled!r}; "
                "write enabled: true or enabled: false"
            )
        if not isinstance(self.ranges, Mapping):
            raise ValueError(
                f"domain_randomization.ranges must be a mapping {{parameter: [low, high]}}, got "
                f"{self.ranges!r}; see conf/domain_randomization/table_ii.yaml"
            )
        unknown = set(self.ranges) - set(PARAMETERS)
        if unknown:
            raise ValueError(
                f"unknown domain randomisation parameters {sorted(unknown)}; "
                f"choose from {list(PARAMETERS)}"
            )
        clean = {name: check_range(name, bounds) for name, bounds in self.ranges.items()}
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
        return cls(
            enabled=cfg.get("enabled", True), ranges=PAPER_RANGES if ranges is None else ranges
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

    @contextmanager
    def hold(self, values: Mapping[str, float]) -> Iterator[None]:
        """Inside the block every draw is exactly ``values`` (parameter -> value, nominal
        elsewhere, no gravity tilt); the configuration is back on exit. Takes effect at the next
        reset. The draws come from degenerate ranges ``[v, v]``, so they use the generator as a
        randomised draw does: the goals drawn from the same generator do not change."""
        unknown = set(values) - set(PARAMETERS)
        if unknown:
            raise ValueError(
                f"unknown physics parameters {sorted(unknown)}; use {list(PARAMETERS)}"
            )
        fixed = self.nominal() | {name: float(v) for name, v in values.items()}
        ranges = {name: (fixed[name], fixed[name]) for name in PARAMETERS}
        saved, self.config = self.config, DomainRandomizationConfig(enabled=True, ranges=ranges)
        try:
            yield
        finally:
            self.config = saved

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

    def read_back(self, model: mujoco.MjModel) -> dict[str, float]:
        """The parameters :meth:`apply` wrote into ``model``, read from it: floor sliding
        friction, shell masses and lambda = gain * lambda_nom / torque_per_psi (wheel friction
        and gravity are not read back)."""
        c = self.snake_config
        gain = model.actuator_gainprm[self._chambers[0], 0]
        return {
            "ground_friction": float(model.geom_friction[self._floor, 0]),
            "head_mass": float(model.body_mass[self._head]),
            "tail_mass": float(model.body_mass[self._tail]),
            "module_mass": float(model.body_mass[self._modules[0]]),
            "max_pressure": float(gain * c.max_pressure / c.torque_per_psi),
        }
