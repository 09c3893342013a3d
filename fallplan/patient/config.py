"""Settings of patient-motion generation, as plain frozen dataclasses (YAML friendly)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from fallplan.errors import ConfigError


@dataclass(frozen=True)
class ModeConfig:
    """Patient settings of one mode (unaided, or walking with the walker).

    ``clearance`` is the radius (m) kept from furniture and walls. For the aided mode it is wider
    than the patient's own (0.2 against 0.1 m) but less than half the walker's width (0.28 m):
    the walker's frame is open at the back and its legs pass beside low furniture and under
    wall-mounted grab bars, and room2's bathroom has 0.35 m gaps that a patient with a walker
    does pass in the authors' scenarios. Speed limits per trajectory are drawn as
    ``v_max ~ N(speed_mean, speed_std)`` clipped to ``[speed_min, speed_max]``; the support
    weight lambda uniformly from ``support_weight`` (low, high).
    """

    clearance: float
    support_weight: tuple[float, float]
    speed_mean: float
    speed_std: float
    speed_min: float
    speed_max: float


UNAIDED = ModeConfig(
    clearance=0.1, support_weight=(2.0, 6.0), speed_mean=0.6, speed_std=0.2, speed_min=0.2, speed_max=1.2
)
AIDED = ModeConfig(
    clearance=0.2, support_weight=(0.0, 0.0), speed_mean=0.5, speed_std=0.15, speed_min=0.2, speed_max=1.0
)


@dataclass(frozen=True)
class WalkingStyle:
    """How a patient times the walk along the solved path (see :mod:`fallplan.patient.style`).

    Attributes
    ----------
    speed_variation : float in [0, 1)
        Depth of a periodic slow-down: the walking rate swings between 1 - speed_variation and 1
        of the planned one.
    speed_period : float
        Period (s) of the slow-down.
    pause_rate : float
        Pauses per second of planned walking (Poisson); 0 for none.
    pause_duration : float
        Seconds standing still in a pause (plus the ramps into and out of it).
    """

    speed_variation: float = 0.0
    speed_period: float = 5.0
    pause_rate: float = 0.0
    pause_duration: float = 1.5

    def __post_init__(self):
        if not 0 <= self.speed_variation < 1:
            raise ConfigError(
                f"generator config: style.speed_variation must be in [0, 1), got {self.speed_variation!r}"
            )
        for name in ("speed_period", "pause_duration"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"generator config: style.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.pause_rate >= 0:
            raise ConfigError(f"generator config: style.pause_rate must be >= 0, got {self.pause_rate!r}")

    @property
    def active(self) -> bool:
        return self.speed_variation > 0 or self.pause_rate > 0


#: The optimiser's own timing (the style of the paper's datasets).
DEFAULT_STYLE = WalkingStyle()
#: A hesitant patient: slows to 60 % of the planned pace every 5 s and pauses about every 12 s.
HESITANT = WalkingStyle(speed_variation=0.4, speed_period=5.0, pause_rate=1 / 12, pause_duration=1.5)
STYLES = {"default": DEFAULT_STYLE, "hesitant": HESITANT}


@dataclass(frozen=True)
class GeneratorConfig:
    """Everything the trajectory optimisation and the activity layer need.

    Attributes
    ----------
    dt : float
        Time step of the waypoints (s).
    horizon : int or None
        Number of steps h; None sizes it from the grid path length and the speed limit.
    max_horizon : int
        Largest h allowed; a patient too slow to arrive within it is reported as a failure.
    max_acceleration : float
        m/s^2.
    max_turn_rate : float
        rad/s, between consecutive walking steps.
    smoothness_weight : float
        Weight of sum_t ||zeta_{t+1} - 2 zeta_t + zeta_{t-1}||^2, a small regulariser that keeps
        the problem well conditioned (1/m^2 of squared-goal-distance units).
    support_softmin : float
        Temperature (m^2) of the soft minimum over support points in d_t.
    samples_per_segment : int
        Clearance samples per waypoint segment (the waypoint and equally spaced points after it).
    end_relaxation_slope, end_free_radius : float
        Near a start or goal that lies inside the clearance band (a toilet alcove, a narrow
        channel), the required clearance is that end's own clearance within ``end_free_radius``
        metres of it, and grows by ``end_relaxation_slope`` per metre beyond.
    obstacle_margin : float
        Obstacles farther than this (m) from the warm-start path are left out of the problem.
    solver : {"snopt", "ipopt"}
    jitter : float
        Start and goal positions are jittered uniformly within this radius (m), inside the
        place's zone when it has one.
    sit_to_stand_duration, stand_to_sit_duration : float
        Seconds spent rising at a sitting start and sitting down at a sitting goal.
    turn_in_place_rate : float
        rad/s when turning on the spot (after rising, before sitting).
    style : WalkingStyle
        The walking style of :meth:`PatientMotionGenerator.generate` (default: the optimiser's
        timing). In YAML, a preset name (``default``, ``hesitant``) or a mapping of its fields.
    """

    dt: float = 0.5
    horizon: int | None = None
    max_horizon: int = 80
    max_acceleration: float = 0.6
    max_turn_rate: float = 1.2
    smoothness_weight: float = 1.0
    support_softmin: float = 0.01
    samples_per_segment: int = 3
    end_relaxation_slope: float = 0.25
    end_free_radius: float = 0.5
    obstacle_margin: float = 0.6
    solver: str = "snopt"
    jitter: float = 0.05
    sit_to_stand_duration: float = 2.0
    stand_to_sit_duration: float = 2.0
    turn_in_place_rate: float = 0.8
    unaided: ModeConfig = UNAIDED
    aided: ModeConfig = AIDED
    style: WalkingStyle = DEFAULT_STYLE

    def __post_init__(self):
        positive = (
            "dt",
            "max_acceleration",
            "max_turn_rate",
            "support_softmin",
            "end_relaxation_slope",
            "turn_in_place_rate",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"generator config: {name} must be > 0, got {getattr(self, name)!r}")
        for name in (
            "jitter",
            "obstacle_margin",
            "smoothness_weight",
            "end_free_radius",
            "sit_to_stand_duration",
            "stand_to_sit_duration",
        ):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"generator config: {name} must be >= 0, got {getattr(self, name)!r}")
        if self.horizon is not None and not 3 <= self.horizon <= self.max_horizon:
            raise ConfigError(
                f"generator config: horizon must be in [3, max_horizon={self.max_horizon}], got {self.horizon!r}"
            )
        if self.samples_per_segment < 1:
            raise ConfigError(f"generator config: samples_per_segment must be >= 1, got {self.samples_per_segment!r}")
        if self.solver not in ("snopt", "ipopt"):
            raise ConfigError(f"generator config: solver must be 'snopt' or 'ipopt', got {self.solver!r}")
        for mode_name in ("unaided", "aided"):
            mode = getattr(self, mode_name)
            if not mode.clearance > 0 or not 0 < mode.speed_min <= mode.speed_max:
                raise ConfigError(
                    f"generator config: {mode_name}: need clearance > 0 and 0 < speed_min <= speed_max, got {mode}"
                )
            if mode.speed_std < 0 or min(mode.support_weight) < 0 or mode.support_weight[0] > mode.support_weight[1]:
                raise ConfigError(
                    f"generator config: {mode_name}: speed_std and support_weight must be >= 0 (low <= high), "
                    f"got {mode}"
                )

    def mode(self, aided: bool) -> ModeConfig:
        return self.aided if aided else self.unaided

    def to_dict(self) -> dict:
        data = asdict(self)
        for mode_name in ("unaided", "aided"):
            data[mode_name]["support_weight"] = list(data[mode_name]["support_weight"])
        if not self.style.active:
            del data["style"]  # the default style leaves earlier manifests and their hashes as they were
        return data

    @staticmethod
    def from_dict(data: dict | None) -> GeneratorConfig:
        """Build from a (YAML) mapping; unknown keys raise :class:`ConfigError`."""
        data = dict(data or {})
        known = {f.name for f in fields(GeneratorConfig)}
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"generator config: unknown keys {sorted(unknown)} (known: {sorted(known)})")
        for mode_name, default in (("unaided", UNAIDED), ("aided", AIDED)):
            if mode_name in data:
                mode = dict(data[mode_name])
                mode_known = {f.name for f in fields(ModeConfig)}
                if set(mode) - mode_known:
                    raise ConfigError(f"generator config: {mode_name}: unknown keys {sorted(set(mode) - mode_known)}")
                if "support_weight" in mode:
                    mode["support_weight"] = tuple(mode["support_weight"])
                data[mode_name] = replace(default, **mode)
        if "style" in data:
            data["style"] = _style_from(data["style"])
        try:
            return GeneratorConfig(**data)
        except TypeError as error:
            raise ConfigError(f"generator config: {error}") from None


def _style_from(value) -> WalkingStyle:
    if isinstance(value, WalkingStyle):
        return value
    if isinstance(value, str):
        if value not in STYLES:
            raise ConfigError(f"generator config: style: unknown preset {value!r} (presets: {', '.join(STYLES)})")
        return STYLES[value]
    if not isinstance(value, dict):
        raise ConfigError(f"generator config: style must be a preset name or a mapping, got {value!r}")
    known = {f.name for f in fields(WalkingStyle)}
    if set(value) - known:
        raise ConfigError(
            f"generator config: style: unknown keys {sorted(set(value) - known)} (known: {sorted(known)})"
        )
    try:
        return WalkingStyle(**{k: float(v) for k, v in value.items()})
    except (TypeError, ValueError) as error:
        raise ConfigError(f"generator config: style: {error}") from None


@dataclass(frozen=True)
class PatientSample:
    """The per-trajectory draws: speed limit, support weight, and start and goal positions."""

    max_speed: float
    support_weight: float
    start_xy: tuple[float, float]
    goal_xy: tuple[float, float]
