"""One typed configuration with the paper's Table 1 defaults, TOML in/out and
per-key overrides (`--set ga.population=60`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..files import parse_toml, read_toml, write_atomic

DEG = math.pi / 180.0
# physics substeps in one control step: past this a flight's step takes minutes
MAX_SUBSTEPS = 1000


class ConfigError(InputError):
    """A configuration key or value that is not acceptable (one clear line)."""


def _rng(lo: float, hi: float) -> dict:
    return {"range": (lo, hi)}


@dataclass
class GenomeRanges:
    """Ranges of every gene (Table 1 and DESIGN.md §2.1); angles in radians. Each
    bound is itself bounded (docs/model.md, "Input limits"): a creature outside
    these cannot be built (a radius or density of 0, a wing of 1000 nested
    segments) or flies in no meaningful way."""

    body_radius: tuple[float, float] = field(default=(0.1, 0.4), metadata=_rng(0.01, 2.0))
    body_length: tuple[float, float] = field(default=(0.6, 1.6), metadata=_rng(0.05, 10.0))
    segments: tuple[int, int] = field(default=(4, 10), metadata=_rng(1, 10))
    segment_length: tuple[float, float] = field(default=(0.2, 0.8), metadata=_rng(0.01, 5.0))
    wing_radius: float = field(default=0.05, metadata=_rng(0.001, 1.0))
    psi: tuple[float, float] = field(default=(10 * DEG, 70 * DEG),
                                     metadata=_rng(-math.pi / 2, math.pi / 2))
    theta: tuple[float, float] = field(default=(0.0, 0.0),
                                       metadata=_rng(-math.pi / 2, math.pi / 2))
    # the θ joint moves ±45° in flight
    theta_motion: float = field(default=45 * DEG, metadata=_rng(0.0, math.pi / 2))
    cycle: tuple[float, float] = field(default=(0.2, 0.6), metadata=_rng(0.01, 100.0))
    control_points: tuple[int, int] = field(default=(2, 6), metadata=_rng(1, 32))
    tail_radius: tuple[float, float] = field(default=(0.2, 1.0), metadata=_rng(0.01, 5.0))
    tail_bend: tuple[float, float] = field(default=(-30 * DEG, 30 * DEG),
                                           metadata=_rng(-math.pi / 2, math.pi / 2))
    tail_twist: tuple[float, float] = field(default=(-30 * DEG, 30 * DEG),
                                            metadata=_rng(-math.pi / 2, math.pi / 2))
    tail_spread: tuple[float, float] = field(default=(30 * DEG, 120 * DEG),
                                             metadata=_rng(1 * DEG, math.pi))
    density: float = field(default=1000.0, metadata=_rng(1.0, 1e5))  # kg/m³
    # research option, 0 in the paper (solid): the share of each wing spar's
    # cross-section that is bore, as in a bird's bones; its mass scales by
    # 1 - spar_hollow (docs/model.md, "Wings")
    spar_hollow: float = field(default=0.0, metadata=_rng(0.0, 0.99))


@dataclass
class ServoConfig:
    """PD position servos sized from inertia (DESIGN.md §2.2)."""

    omega: float = field(default=160.0, metadata=_rng(1.0, 1e4))  # rad/s
    zeta: float = field(default=1.0, metadata=_rng(0.0, 10.0))
    # torque limit = torque_limit * g * (outboard mass moment about the joint axis):
    # the servo can hold this many times its outboard weight out horizontally
    torque_limit: float = field(default=10.0, metadata=_rng(0.0, 1e6))
    # joint armature (rotor inertia) as a fraction of the composite inertia:
    # without it coupled joint modes outrun the substep (docs/model.md)
    armature: float = field(default=0.5, metadata=_rng(0.0, 10.0))
    # research option (0 = off, the paper): a passive spring on every wing joint,
    # its stiffness this multiple of (composite inertia + armature)·(2π/cycle)²,
    # its rest at the joint's mean target; 1 makes each joint resonate at the
    # gait's wingbeat (docs/model.md, "Servos": elastic wings)
    elastic: float = field(default=0.0, metadata=_rng(0.0, 100.0))


@dataclass
class AeroConfig:
    """Lift/drag curves and resistance (DESIGN.md §2.4)."""

    enabled: bool = True
    rho: float = field(default=1.21, metadata=_rng(0.0, 1e3))
    cl0: float = field(default=0.15, metadata=_rng(-10.0, 10.0))
    cl_slope: float = field(default=4.0, metadata=_rng(0.0, 100.0))
    alpha_stall: float = field(default=17 * DEG, metadata=_rng(0.01, math.pi / 2))
    stall_sharpness: float = field(default=50.0, metadata=_rng(1e-3, 1e4))
    cd0: float = field(default=0.05, metadata=_rng(0.0, 10.0))
    induced: float = field(default=0.08, metadata=_rng(0.0, 10.0))
    cd_max: float = field(default=1.2, metadata=_rng(0.0, 10.0))
    body_cd: float = field(default=1.0, metadata=_rng(0.0, 10.0))
    film_subdivisions: int = field(default=2, metadata=_rng(1, 8))
    # scale each film patch's force by the share of it that no other film covers
    # along its normal at rest, so stacked films lift once (docs/model.md, "Film
    # shielding"); off: the paper's sum over every triangle
    film_shielding: bool = False
    # research option: each wing spar feels eqs. 7-10 as the fuselage does (its
    # capsule's drag and rotational damping, C_D body_cd); off: the paper's spars,
    # which feel no air (docs/model.md, "Wings")
    spar_drag: bool = False


@dataclass
class SimConfig:
    """Time stepping and start state."""

    control_dt: float = field(default=0.05, metadata=_rng(1e-4, 1.0))  # the paper's step
    substep: float = field(default=0.005, metadata=_rng(1e-5, 0.1))  # physics step
    altitude: float = field(default=1000.0, metadata=_rng(0.0, 1e6))
    speed: float = field(default=50.0, metadata=_rng(0.0, 1e3))
    # a lateral disturbance at the start (rad/s about the forward axis): the
    # symmetric flight of 0 never tests whether a creature keeps its bank
    roll_rate: float = field(default=0.0, metadata=_rng(-100.0, 100.0))
    gravity: float = field(default=9.81, metadata=_rng(0.0, 100.0))
    # the periodic controllers: "cosine", eq. 1's half cosines from point to
    # point (the paper's), or "fourier" (research option), the trigonometric
    # polynomial of lowest degree through the points (docs/model.md, "Controllers")
    controller: str = "cosine"
    blowup_speed: float = field(default=1000.0, metadata=_rng(1.0, 1e6))

    @property
    def substeps(self) -> int:
        return max(1, round(self.control_dt / self.substep))


@dataclass
class FitnessConfig:
    """Stage-1 fitness (eq. 11) and its early ends."""

    steps: int = field(default=500, metadata=_rng(1, 10**7))
    ka: float = field(default=20.0, metadata=_rng(-1e6, 1e6))
    kb: float = field(default=1.0, metadata=_rng(-1e6, 1e6))
    kc: float = field(default=2.0, metadata=_rng(-1e6, 1e6))
    cull_fraction: float = field(default=0.25, metadata=_rng(0.0, 1.0))
    cull_ratio: float = field(default=0.2, metadata=_rng(0.0, 1.0))


@dataclass
class GAConfig:
    """The paper's generational GA (Results section)."""

    population: int = field(default=200, metadata=_rng(2, 10**6))
    generations: int = field(default=100, metadata=_rng(0, 10**6))
    elite: float = field(default=0.2, metadata=_rng(0.0, 1.0))
    copy: float = field(default=0.3, metadata=_rng(0.0, 1.0))
    crossover: float = field(default=0.3, metadata=_rng(0.0, 1.0))
    graft: float = field(default=0.3, metadata=_rng(0.0, 1.0))
    random: float = field(default=0.1, metadata=_rng(0.0, 1.0))
    tournament: float = field(default=0.9, metadata=_rng(0.5, 1.0))
    mutation_rate: float = field(default=0.1, metadata=_rng(0.0, 1.0))
    mutation_scale: float = field(default=0.1, metadata=_rng(0.0, 10.0))
    crossover_points: tuple[int, int] = field(default=(1, 1), metadata=_rng(1, 1000))


@dataclass
class Stage1Config:
    """Optional energy-holding fitness term added to eq. 11 (DESIGN.md §2.5), off by
    default; scored from the recorded flight, meant for flights of 30 s or more."""

    energy: bool = False
    # fitness per metre of energy height z + v²/2g gained from `settle` s to the end
    energy_weight: float = field(default=1.0, metadata=_rng(0.0, 1e6))
    settle: float = field(default=5.0, metadata=_rng(0.0, 1e6))  # s
    power_budget: float = field(default=200.0, metadata=_rng(0.0, 1e9))  # W/kg
    # fitness lost per W/kg above the budget per second aloft
    power_weight: float = field(default=1.0, metadata=_rng(0.0, 1e6))
    attitude_limit: float = field(default=60 * DEG, metadata=_rng(0.0, math.pi))
    # fitness lost per radian·second of roll or pitch beyond the limit
    attitude_weight: float = field(default=20.0, metadata=_rng(0.0, 1e6))
    # research option (0 = off, the paper): a flapping stroke (the wing-root θ
    # joints) of at least this many degrees peak to peak from `settle` s on, as
    # flown; fitness lost per degree short of it (docs/model.md, "Stage 1
    # fitness option")
    min_stroke: float = field(default=0.0, metadata=_rng(0.0, 180.0))
    stroke_weight: float = field(default=50.0, metadata=_rng(0.0, 1e6))
    # research option (0 = off, the paper): a Strouhal number f·A/U of at least
    # this from `settle` s on, as flown (the wingtips' excursion, sim/metrics.py);
    # fitness lost per unit short of it (50 per 0.01 by default)
    min_strouhal: float = field(default=0.0, metadata=_rng(0.0, 10.0))
    strouhal_weight: float = field(default=5000.0, metadata=_rng(0.0, 1e9))


@dataclass
class GaitConfig:
    """`patagia gait` (not in the paper; docs/model.md "Gait search"): CMA-ES
    over a kept body's wing gait (model/gait.py), each candidate flown
    `steps` control steps from sim.speed; its cost is the steady sink rate plus
    penalties for servo power above `power_budget`, a Strouhal number below
    `min_strouhal` and a root stroke below `min_stroke` (stages/gait.py)."""

    population: int = field(default=16, metadata=_rng(2, 10**6))
    generations: int = field(default=160, metadata=_rng(0, 10**6))
    sigma: float = field(default=0.3, metadata=_rng(1e-6, 100.0))  # CMA-ES's first step
    steps: int = field(default=1200, metadata=_rng(1, 10**7))  # a flight: 60 s
    points: int = field(default=4, metadata=_rng(2, 4))  # 4 (stroke and feather) or 2
    power_budget: float = field(default=180.0, metadata=_rng(0.0, 1e9))  # W/kg
    min_strouhal: float = field(default=0.22, metadata=_rng(0.0, 10.0))
    min_stroke: float = field(default=32.0, metadata=_rng(0.0, 180.0))  # degrees
    # research option (off: the body is kept): the search also moves each wing
    # segment's length and neutral sweep ψ about the body's (model/gait.py)
    shape: bool = False


@dataclass
class Stage2Config:
    """The path-following network and its GA (DESIGN.md §2.6)."""

    population: int = field(default=200, metadata=_rng(2, 10**6))
    generations: int = field(default=300, metadata=_rng(0, 10**6))
    steps: int = field(default=1000, metadata=_rng(1, 10**7))
    optimizer: str = "ga"  # ga or cmaes
    hidden_ratio: float = field(default=1.0, metadata=_rng(0.01, 4.0))  # H / inputs (1-2)
    init_scale: float = field(default=0.1, metadata=_rng(0.0, 100.0))  # initial weight std
    cmaes_sigma: float = field(default=0.1, metadata=_rng(1e-6, 100.0))
    k1: float = field(default=1.0, metadata=_rng(-1e6, 1e6))
    k2: float = field(default=3.0, metadata=_rng(-1e6, 1e6))
    k3: float = field(default=2.0, metadata=_rng(-1e6, 1e6))
    penalty_heading: float = field(default=1e6, metadata=_rng(0.0, 1e12))  # P (eq. 13)
    penalty_blowup: float = field(default=2e6, metadata=_rng(0.0, 1e12))   # Q
    check_alpha: float = field(default=0.25, metadata=_rng(0.0, 1.0))  # eq. 14 α
    # the GA's breeding (optimizer "ga"; search/ga.py), as ga.* for stage 1: the
    # elite fraction kept, and children that copy a parent (the fitter with
    # probability `tournament`), cross, graft or are random (these four sum to 1)
    elite: float = field(default=0.2, metadata=_rng(0.0, 1.0))
    copy: float = field(default=0.3, metadata=_rng(0.0, 1.0))
    crossover: float = field(default=0.3, metadata=_rng(0.0, 1.0))
    graft: float = field(default=0.3, metadata=_rng(0.0, 1.0))
    random: float = field(default=0.1, metadata=_rng(0.0, 1.0))
    tournament: float = field(default=0.9, metadata=_rng(0.5, 1.0))
    crossover_points: tuple[int, int] = field(default=(1, 4), metadata=_rng(1, 1000))
    mutation_rate: float = field(default=0.05, metadata=_rng(0.0, 1.0))
    mutation_scale: float = field(default=0.1, metadata=_rng(0.0, 100.0))
    target_time: float = field(default=1.0, metadata=_rng(0.0, 100.0))  # τ, s
    target_min: float = field(default=5.0, metadata=_rng(0.0, 1e4))     # L_min, m
    lookahead: int = field(default=3, metadata=_rng(1, 1000))  # segments searched ahead
    # completion: the arc length of the path passed within this distance, m
    reach_distance: float = field(default=20.0, metadata=_rng(0.0, 1e9))
    # network input scales
    position_scale: float = field(default=0.02, metadata=_rng(0.0, 1e3))
    velocity_scale: float = field(default=0.02, metadata=_rng(0.0, 1e3))
    gyro_scale: float = field(default=1.0, metadata=_rng(0.0, 1e3))
    # the gyro's 3 inputs: "rate" (body angular velocity, rad/s) or "gravity"
    # (the unit down direction in body axes: roll and pitch), DESIGN.md §2.6
    gyro: str = "rate"
    # end a training flight at its heading failure (cheaper); off, as the paper:
    # the flight goes on, so a failure's mean f (eq. 13) covers the rest of it
    abort_heading_failures: bool = False
    # end a flight when its closest path point is the path's last point: the
    # path is done, and flying on would add the distance to that end point to
    # the mean distance and to eq. 12 (docs/model.md); false: the fixed period
    end_at_path_end: bool = True
    # what the optimizer minimises: "paper" (eq. 12 in the groups of eq. 13) or
    # "distance" (mean distance to the path - completion_weight x completion,
    # blow-ups still + penalty_blowup): the paper's groups put almost every
    # early controller in one flat group; this one ranks them by how close
    # they fly (docs/model.md, Stage 2)
    objective: str = "paper"
    completion_weight: float = field(default=1000.0, metadata=_rng(0.0, 1e9))  # m
    path_glide_ratio: float = field(default=6.0, metadata=_rng(0.0, 1e3))
    random_difficulty: float = field(default=0.5, metadata=_rng(0.0, 1.0))
    # the start network: "zero" (the paper's: the stage-1 gait exactly) or
    # "structured" (roll, pitch and yaw units; model/structured.py)
    init: str = "zero"
    # what the optimizer searches: "full" (every weight, the paper's) or
    # "structured" (the structured law's parameters; the network stays the paper's)
    search: str = "full"
    # train first on easier built-in paths, then on the given ones (stages/curriculum.py)
    curriculum: bool = False
    # set the start speed, the paths' glide slope, the target's lead time and the
    # flight length from the creature's trim (model/trim.py), where not given
    from_trim: bool = False
    # objective + this x the tail's mean motion a control step (degrees of bend and
    # twist): the tail pose is set directly, at no cost, so a search may let it chatter
    tail_motion_weight: float = field(default=0.0, metadata=_rng(0.0, 1e6))
    # on random:K, the brain kept is the one of the last generations' bests and
    # CMA-ES's mean that scores best on this many other random paths (each
    # generation's best was judged on only its own K); 0: the search's best, the paper's
    validation_paths: int = field(default=0, metadata=_rng(0, 1000))


@dataclass
class Config:
    genome: GenomeRanges = field(default_factory=GenomeRanges)
    servo: ServoConfig = field(default_factory=ServoConfig)
    aero: AeroConfig = field(default_factory=AeroConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    fitness: FitnessConfig = field(default_factory=FitnessConfig)
    ga: GAConfig = field(default_factory=GAConfig)
    stage2: Stage2Config = field(default_factory=Stage2Config)
    stage1: Stage1Config = field(default_factory=Stage1Config)
    gait: GaitConfig = field(default_factory=GaitConfig)

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for sec in dataclasses.fields(self):
            section = getattr(self, sec.name)
            out[sec.name] = {
                f.name: _to_plain(getattr(section, f.name)) for f in dataclasses.fields(section)
            }
        return out

    @classmethod
    def from_dict(cls, data: Any, where: str = "config", base: Config | None = None) -> Config:
        """A config from plain data; keys it lacks keep `base`'s values (default:
        Config(), Table 1)."""
        cfg = cls() if base is None else cls.from_dict(base.to_dict())
        if not isinstance(data, dict):
            raise ConfigError(f"{where}: expected a table of sections, got {type(data).__name__}")
        for name, values in data.items():
            if name not in _sections(cfg):
                raise ConfigError(f"{where}: unknown section {name!r} (known: "
                                  f"{', '.join(_sections(cfg))})")
            if not isinstance(values, dict):
                raise ConfigError(f"{where}: section {name!r} must be a table")
            for key, value in values.items():
                cfg.set(f"{name}.{key}", value)
        cfg.validate()
        return cfg

    @classmethod
    def load(cls, path: str | Path, base: Config | None = None) -> Config:
        """A TOML config file; keys it lacks keep `base`'s values (default: Table 1)."""
        p = Path(path)
        return cls.from_dict(read_toml(p, "config", ConfigError), where=str(p), base=base)

    def dumps(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.to_dict())

    def save(self, path: str | Path) -> None:
        """Write the config as TOML, atomically (patagia.files)."""
        write_atomic(path, self.dumps())

    # ------------------------------------------------------------ overrides
    def set(self, key: str, value: Any) -> None:
        """Set `section.name` to `value` (a string is parsed as TOML, else taken as is)."""
        section_name, _, name = key.partition(".")
        if not name or section_name not in _sections(self):
            raise ConfigError(f"unknown config key {key!r} (expected section.name, sections: "
                              f"{', '.join(_sections(self))})")
        section = getattr(self, section_name)
        fields = {f.name: f for f in dataclasses.fields(section)}
        if name not in fields:
            raise ConfigError(f"unknown config key {key!r} (known in {section_name}: "
                              f"{', '.join(fields)})")
        current = getattr(section, name)
        if isinstance(value, str) and not isinstance(current, str):
            value = _parse_value(key, value)
        setattr(section, name, _coerce(key, current, value, fields[name]))

    def apply_overrides(self, items: list[str]) -> None:
        for item in items:
            key, eq, value = item.partition("=")
            if not eq:
                raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
            self.set(key.strip(), value.strip())
        self.validate()

    def changes(self, items: list[str]) -> list[tuple[str, str, Any]]:
        """(item, key, current value) for each `--set` item that would change this
        config; items that repeat its values are left out (a resumed run's command
        line may repeat the settings it was started with). Bad items raise as in
        `apply_overrides`."""
        out = []
        for item in items:
            trial = Config.from_dict(self.to_dict())
            trial.apply_overrides([item])
            if trial.to_dict() != self.to_dict():
                key = item.partition("=")[0].strip()
                section, _, name = key.partition(".")
                out.append((item, key, getattr(getattr(self, section), name)))
        return out

    def validate(self) -> None:
        for name, g in (("ga", self.ga), ("stage2", self.stage2)):
            total = g.copy + g.crossover + g.graft + g.random
            if abs(total - 1.0) > 1e-6:
                raise ConfigError(f"{name}.copy + {name}.crossover + {name}.graft + "
                                  f"{name}.random = {total:g}, expected 1")
            lo, hi = g.crossover_points
            if not 1 <= lo <= hi:
                raise ConfigError(f"{name}.crossover_points = {[lo, hi]}: expected "
                                  "[lo, hi] with 1 <= lo <= hi")
        if self.stage2.optimizer not in ("ga", "cmaes"):
            raise ConfigError(f"stage2.optimizer = {self.stage2.optimizer!r}: expected "
                              "'ga' or 'cmaes'")
        if self.stage2.objective not in ("paper", "distance"):
            raise ConfigError(f"stage2.objective = {self.stage2.objective!r}: expected "
                              "'paper' or 'distance'")
        for key, allowed in (("init", ("zero", "structured")), ("search", ("full", "structured"))):
            value = getattr(self.stage2, key)
            if value not in allowed:
                raise ConfigError(f"stage2.{key} = {value!r}: expected "
                                  f"{' or '.join(map(repr, allowed))}")
        if self.stage2.search == "structured" and self.stage2.optimizer != "cmaes":
            raise ConfigError("stage2.search = 'structured' searches a few parameters with "
                              "CMA-ES: it needs stage2.optimizer = 'cmaes'")
        if self.sim.controller not in ("cosine", "fourier"):
            raise ConfigError(f"sim.controller = {self.sim.controller!r}: expected 'cosine' or "
                              "'fourier'")
        if self.gait.points not in (2, 4):
            raise ConfigError(f"gait.points = {self.gait.points}: expected 2 or 4")
        if self.stage2.gyro not in ("rate", "gravity"):
            raise ConfigError(f"stage2.gyro = {self.stage2.gyro!r}: expected 'rate' or "
                              "'gravity'")
        for name in ("body_radius", "body_length", "segments", "segment_length", "psi", "theta",
                     "cycle", "control_points", "tail_radius", "tail_bend", "tail_twist",
                     "tail_spread"):
            lo, hi = getattr(self.genome, name)
            if lo > hi:
                raise ConfigError(f"genome.{name} = [{lo}, {hi}]: lower bound above upper")
        if self.genome.segments[0] < 1:
            raise ConfigError("genome.segments: a wing needs at least 1 segment")
        if self.genome.control_points[0] < 1:
            raise ConfigError("genome.control_points: at least 1 control point")
        ratio = self.sim.control_dt / self.sim.substep
        if abs(ratio - round(ratio)) > 1e-6:
            raise ConfigError(f"sim.control_dt / sim.substep = {ratio:g}: expected a whole "
                              "number of substeps")
        if not 1 <= round(ratio) <= MAX_SUBSTEPS:
            raise ConfigError(f"sim.control_dt / sim.substep = {ratio:g}: expected 1 to "
                              f"{MAX_SUBSTEPS} substeps per control step")
        for key in ("min_stroke", "min_strouhal"):
            if getattr(self.stage1, key) > 0 and not self.stage1.energy:
                raise ConfigError(f"stage1.{key} is part of the energy term: it needs "
                                  "stage1.energy = true")
        if self.stage1.energy and self.sim.gravity <= 0:
            raise ConfigError("stage1.energy = true needs sim.gravity > 0 (the energy height "
                              "z + v²/2g divides by it)")


# ------------------------------------------------------------------ presets
# Config() is the paper's Table 1 (and DESIGN.md where the paper is silent).
# Each command runs by default with its `patagia` preset on top: the settings
# that deliver a flyer (evolve) and a path follower (train), measured in
# benchmarks/RESULTS.md and argued in docs/model.md ("Presets"). `--preset
# paper` runs with Table 1 alone: eq. 11 and its start, the zero network,
# eq. 12-13. A --config file and --set items go on top of either.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "patagia": {
        "evolve": {"stage1.energy": True, "stage1.energy_weight": 15.0, "fitness.steps": 600,
                   "sim.roll_rate": 0.5, "ga.population": 100, "ga.generations": 70},
        "train": {"stage2.init": "structured", "stage2.search": "structured",
                  "stage2.optimizer": "cmaes", "stage2.cmaes_sigma": 1.0,
                  "stage2.objective": "distance", "stage2.curriculum": True,
                  "stage2.from_trim": True, "stage2.gyro": "gravity",
                  "stage2.population": 24, "stage2.generations": 150,
                  "stage2.tail_motion_weight": 5.0, "stage2.validation_paths": 10},
        # the research options without which no gait beat its own glide by more
        # than 4% (benchmarks/RESULTS.md, docs/model.md "Gait search"); and, as a
        # body's own gait is replaced, a body of any number of control points
        # (1: a glider bred with its wings held)
        "gait": {"sim.controller": "fourier", "servo.elastic": 1.0,
                 "servo.torque_limit": 50.0, "genome.spar_hollow": 0.75, "sim.speed": 22.0,
                 "genome.control_points": (1, 6)},
    },
    "paper": {},
}
PRESET_NAMES = tuple(PRESETS)


def preset(name: str, command: str) -> Config:
    """Config() with preset `name`'s settings for `command` (evolve, train, gait; other
    commands have none) on top."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r} (known: {', '.join(PRESET_NAMES)})")
    cfg = Config()
    for key, value in PRESETS[name].get(command, {}).items():
        cfg.set(key, value)
    cfg.validate()
    return cfg


def _sections(cfg: Config) -> list[str]:
    return [f.name for f in dataclasses.fields(cfg)]


def _to_plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def _parse_value(key: str, text: str) -> Any:
    """One TOML value; a bare word is returned as is (the type checks judge it).
    A line break would let the text go on as more TOML (a table, another key)
    that is then dropped: refused."""
    if "\n" in text or "\r" in text:
        raise ConfigError(f"{key}: a --set value is one line (no line breaks)")
    try:
        return parse_toml(f"v = {text}", f"--set {key}", ConfigError)["v"]
    except ConfigError as e:
        if "not valid TOML" in str(e):
            return text
        raise


def _finite(v: float | int) -> float | None:
    """`v` as a float, or None when it is not finite (or an integer beyond floats)."""
    try:
        x = float(v)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def _coerce(key: str, current: Any, value: Any, f: dataclasses.Field) -> Any:
    def bad(expected: str) -> ConfigError:
        return ConfigError(f"{key} = {value!r}: expected {expected}")

    if isinstance(current, str):
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise bad("an integer")
        out: Any = value
    elif isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad("a number")
        out = _finite(value)
        if out is None:
            raise bad("a finite number")
    elif isinstance(current, tuple):
        if not isinstance(value, list | tuple) or len(value) != len(current):
            raise bad(f"a list of {len(current)} numbers")
        items = []
        for cur, v in zip(current, value, strict=True):
            x = None if isinstance(v, bool) or not isinstance(v, int | float) else _finite(v)
            if x is None:
                raise bad(f"a list of {len(current)} finite numbers")
            if isinstance(cur, int) and not x.is_integer():
                raise bad(f"a list of {len(current)} integers")
            items.append(int(x) if isinstance(cur, int) else x)
        rng = f.metadata.get("range")
        if rng is not None and not all(rng[0] <= x <= rng[1] for x in items):
            raise ConfigError(f"{key} = {value!r}: expected values in [{rng[0]:g}, {rng[1]:g}]")
        return tuple(items)
    else:
        raise bad(type(current).__name__)
    rng = f.metadata.get("range")
    if rng is not None and not (rng[0] <= out <= rng[1]):
        raise ConfigError(f"{key} = {value!r}: expected a value in [{rng[0]:g}, {rng[1]:g}]")
    return out
