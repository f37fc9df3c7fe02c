"""Physical and timing parameters of the soft snake (paper Sec. II-III, Table II; see
docs/design.md §5).

Every number that shapes the MuJoCo model or the actuation lives here, so a domain-randomised
snake is just another :class:`SnakeConfig`. Calibration of the defaults is recorded in
``tests/test_snake_calibration.py`` (see the comments on each field).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WHEEL_MODELS = ("free", "ratchet")

# Table II ranges (domain randomisation table of the paper), checked in __post_init__.
TABLE_II = {
    "ground_friction": (0.1, 1.5),
    "wheel_friction": (0.05, 0.10),
    "module_mass": (0.035, 0.075),
    "tail_mass": (0.065, 0.085),
    "head_mass": (0.075, 0.125),
    "max_pressure": (5.0, 12.0),
}


@dataclass(frozen=True)
class SnakeConfig:
    """Soft snake with ``n_links`` pneumatic links between rigid wheeled modules.

    Geometry (metres, kilograms): head, ``n_links`` soft links of midline length ``link_length``
    (each ``segments_per_link`` yaw-hinge segments), ``n_links - 1`` rigid modules between the
    links, and a tail. Each rigid module (head and tail included) carries two passive sphere
    wheels on hinges whose axles are perpendicular to the body axis.

    Link mechanics are given per link and spread over its segments: a link of bending stiffness
    ``bend_stiffness`` (N m/rad) built from k segments in series uses k * bend_stiffness per
    hinge, so a torque tau bends the whole link by delta = tau / bend_stiffness whatever k is
    (same for ``bend_damping``, N m s/rad). Each segment hinge is limited to
    +-``max_link_bend`` / k, so a link's total bend saturates near ``max_link_bend`` (rad).

    Actuation (paper Sec. III): chamber pressure command c = lambda * |psi| on the extensor
    (psi > 0) or flexor (psi < 0), lambda = ``max_pressure`` (psi units, Table II 5-12); bending
    torque = ``torque_per_psi`` * p for chamber pressure p, which follows c by one of two laws:

    - ``fill_rate = None`` (default): first-order lag dp/dt = (c - p) / ``pressure_lag`` (MuJoCo
      ``filterexact``; inflation and deflation share the time constant).
    - ``fill_rate = r_f`` (psi/s): flow-limited chamber, dp/dt = +r_f while p < c,
      dp/dt = -r_v while p > c (r_v = ``vent_rate``, default r_f), p = c once reached; so
      p(t) = min(c, p_0 + r_f t) when filling towards a held c (MuJoCo ``integrator`` clamped
      at c, exact). ``pressure_lag`` is then unused. Physical: valve flow is choked (sonic) while
      the supply is above 1/0.528 times the chamber's absolute pressure, so the mass flow
      m' = C_d A p_s sqrt(gamma / (R T)) (2 / (gamma + 1))^((gamma + 1) / (2 (gamma - 1))) does
      not depend on p and an isothermal soft chamber fills at the constant rate
      dp/dt = m' R T / (V + p dV/dp). Venting to the atmosphere from a few psi is subsonic, so
      a constant r_v is an approximation (see README for r_v < r_f).

    Recalibration preset (envs/snake/README.md "K_f as the speed lever"):
    :data:`PAPER_KF_CALIBRATION` = ``SnakeConfig(fill_rate=3.5)``, the one change from the defaults,
    and the snake of the Hydra configs (``conf/snake/paper_kf.yaml``). Physics in one line: choked
    valve flow (e.g. 40 psig supply, C_d A = 0.016 mm^2, valve plus tether tubing) into a soft
    chamber of effective volume V + p dV/dp ~ 50 mL (20 mL + 14.7 psi x 2 mL/psi) fills at ~3.5
    psi/s. Consequence (measured, README): the bend amplitude of a fast CPG rhythm is set by the
    flow (r_f x the fill time, whatever the tonic amplitude) and grows with the period, so speed
    rises with K_f at every amplitude and the amplitude hardly matters (paper Sec. IV-C).
    ``SnakeConfig()`` itself keeps the first, lagged chambers (preset ``lagged``), which the configs
    saved before the switch rebuild.

    Friction (docs/design.md §5): ``ground_friction`` (Table II 0.1-1.5) is the sliding friction of
    every wheel-ground contact (the floor has contact priority, so MuJoCo uses the floor's value
    rather than the max of the pair); it is what resists sideways sliding, since a wheel rolls
    along the body axis on its hinge. ``wheel_friction`` (Table II 0.05-0.10) is the wheels'
    rolling-resistance coefficient C_rr: each wheel hinge gets Coulomb friction loss
    C_rr * N * r_wheel with N the wheel's static share of the snake's weight.

    ``wheel_model``: ``"free"`` wheels roll both ways; ``"ratchet"`` wheels roll forward only
    (an actuator with zero gain, bias -``ratchet_damping`` * qvel and a one-sided force range
    resists backward rolling; no force when rolling forward).
    """

    n_links: int = 4
    segments_per_link: int = 4
    link_length: float = 0.10
    link_radius: float = 0.018
    link_mass: float = 0.04
    module_length: float = 0.045
    module_radius: float = 0.022
    module_mass: float = 0.055
    head_mass: float = 0.10
    tail_mass: float = 0.075
    wheel_radius: float = 0.015
    wheel_mass: float = 0.004
    wheel_track: float = 0.032
    # Calibrated at the RL operating point: the paper's decoder u^e = sigmoid(a), u^f = 1 - u^e
    # puts the tonic amplitude at ~0.5 (CPG psi amplitude 0.45). Batched sweeps (tonic 0.4, 0.5,
    # 0.8, 1.0 x K_f 0.45..1.05, 12 s) of torque_per_psi {0.025, 0.04, 0.05}, pressure_lag 0.25,
    # bend_damping {0.002, 0.01, 0.02}, max_link_bend {0.45..1.5}. Chosen: torque_per_psi 0.05 ->
    # tonic 0.5 slithers head first at 0.049 -> 0.109 m/s over K_f 0.45 -> 1.05 (0.10 at K_f = 1,
    # paper 0.083), rising monotonically; at 0.025 it crawled at 0.02 m/s flat in K_f, at 0.04
    # 0.043 m/s flat. max_link_bend 1.3 rad (segment hinge limits, a soft pneumatic link cannot
    # bend without bound) keeps tonic 0.8-1.0 head first (unlimited links bent 2.5-2.9 rad and
    # went tail first at tonic 1.0), but above tonic ~0.6 the snake switches to a fast low-slip
    # gait (0.3-0.45 m/s, speed no longer monotone in K_f); neither lower limits (0.45-0.8), more
    # damping nor a chamber pressure cap removed that switch. More damping slows tonic 0.5.
    bend_stiffness: float = 0.05
    bend_damping: float = 0.002
    pressure_lag: float = 0.25
    max_link_bend: float = 1.3  # rad, total bend of a link at its segment-hinge limits
    max_pressure: float = 8.0
    torque_per_psi: float = 0.05
    ground_friction: float = 0.8
    wheel_friction: float = 0.07
    # Ratchet wheels: head-first travel under the CPG's head-to-tail wave over the whole Table II
    # ground friction range (0.1, 0.8, 1.5 tested). Free wheels also go head-first at K_f = 1
    # but crawl at K_f = 0.45 (< 0.01 m/s vs 0.05 m/s), so the ratchet reading of the paper's
    # "one direction wheels" is the default. Low ground friction (0.1-0.3) makes the head swing
    # widely (about +-2 rad at K_f = 1) and faster; 1.5 flattens the K_f dependence.
    wheel_model: str = "ratchet"
    ratchet_damping: float = 0.01
    ratchet_max_torque: float = 1.0
    # Flow-limited chambers (psi/s; None = the first-order lag above). See the class docstring
    # and envs/snake/README.md for the candidate measurements that led to PAPER_KF_CALIBRATION.
    fill_rate: float | None = None
    vent_rate: float | None = None  # None = fill_rate (only with fill_rate)
    timestep: float = 0.002
    control_timestep: float = 0.05
    cpg_dt: float = 0.005
    kf_min: float = 0.45
    kf_max: float = 1.05

    def __post_init__(self) -> None:
        for name in ("n_links", "segments_per_link"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{name} must be an int, got {value!r}.")
        if self.n_links < 2:
            raise ValueError(f"n_links must be >= 2, got {self.n_links}.")
        if self.segments_per_link < 1:
            raise ValueError(f"segments_per_link must be >= 1, got {self.segments_per_link}.")
        positive = (
            "link_length link_radius link_mass module_length module_radius module_mass head_mass "
            "tail_mass wheel_radius wheel_mass wheel_track bend_stiffness pressure_lag "
            "max_link_bend max_pressure torque_per_psi ground_friction timestep control_timestep "
            "cpg_dt "
            "kf_min kf_max ratchet_damping ratchet_max_torque"
        ).split()
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}.")
        for name in ("bend_damping", "wheel_friction"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}.")
        for name in ("fill_rate", "vent_rate"):
            value = getattr(self, name)
            if value is not None and not (
                isinstance(value, int | float)
                and not isinstance(value, bool)
                and math.isfinite(value)
                and value > 0
            ):
                raise ValueError(
                    f"{name} must be None or a positive finite number (psi/s), got {value!r}."
                )
        if self.vent_rate is not None and self.fill_rate is None:
            raise ValueError(
                "vent_rate needs fill_rate: the flow-limited chamber model is on only when "
                f"fill_rate is set (got vent_rate={self.vent_rate}, fill_rate=None)."
            )
        if self.wheel_model not in WHEEL_MODELS:
            raise ValueError(
                f"wheel_model must be one of {WHEEL_MODELS}, got {self.wheel_model!r}."
            )
        if self.kf_min > self.kf_max:
            raise ValueError(f"kf_min ({self.kf_min}) must be <= kf_max ({self.kf_max}).")
        for fine, coarse in (("timestep", "control_timestep"), ("cpg_dt", "control_timestep")):
            ratio = getattr(self, coarse) / getattr(self, fine)
            if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
                raise ValueError(
                    f"control_timestep ({self.control_timestep}) must be a whole multiple of "
                    f"{fine} ({getattr(self, fine)}); got ratio {ratio}."
                )

    @property
    def flow_limited(self) -> bool:
        """True if the chambers follow the flow-limited law (``fill_rate`` set)."""
        return self.fill_rate is not None

    @property
    def vent_rate_or_fill(self) -> float | None:
        """Venting rate r_v (psi/s) of the flow-limited law: ``vent_rate``, else ``fill_rate``."""
        return self.fill_rate if self.vent_rate is None else self.vent_rate

    @classmethod
    def preset(cls, name: str) -> SnakeConfig:
        """A named configuration of :data:`PRESETS` (``"lagged"``, ``"paper_kf"``)."""
        if name not in PRESETS:
            raise ValueError(f"unknown snake preset {name!r}; use one of {sorted(PRESETS)}.")
        return PRESETS[name]

    @property
    def n_substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.control_timestep / self.timestep)

    @property
    def n_modules(self) -> int:
        """Rigid wheeled modules: head, n_links - 1 connectors, tail."""
        return self.n_links + 1

    @property
    def total_mass(self) -> float:
        """Mass of the whole snake including wheels (kg)."""
        return (
            self.head_mass
            + self.tail_mass
            + (self.n_links - 1) * self.module_mass
            + self.n_links * self.link_mass
            + 2 * self.n_modules * self.wheel_mass
        )

    def outside_table_ii(self) -> list[str]:
        """Names of parameters outside the paper's Table II ranges (empty if all inside)."""
        return [
            f"{name}={getattr(self, name)} not in [{lo}, {hi}]"
            for name, (lo, hi) in TABLE_II.items()
            if not lo <= getattr(self, name) <= hi
        ]


#: The recalibration (envs/snake/README.md "K_f as the speed lever"): flow-limited chambers
#: filling and venting at 3.5 psi/s; everything else as ``SnakeConfig()``. It is the default
#: snake of the Hydra configs (``conf/snake/paper_kf.yaml``); ``SnakeConfig()`` itself stays the
#: first, lagged calibration, which configs saved before (``env.factory.snake: {}``) rebuild.
PAPER_KF_CALIBRATION = SnakeConfig(fill_rate=3.5)

#: Named snake configurations (:meth:`SnakeConfig.preset`), as ``conf/snake/<name>.yaml``.
PRESETS = {"lagged": SnakeConfig(), "paper_kf": PAPER_KF_CALIBRATION}
