"""Rig configuration: a YAML file validated into typed models.

Validation says where and what: ``<file>: <key.path>: expected ..., found ...``. Unknown keys
are rejected (with a suggestion), physically impossible values (negative resistance, zero
turns, NaN, non-monotonic tables) are rejected, and a warning is issued when a pad's stated
inductance disagrees with μ0 μr N² A_g / l by more than 10 %.

Paths inside a configuration (B-H tables, inductance tables, supply CSV) are resolved relative
to the configuration file; ``package:<name>`` names magbrake_sim's bundled data (``shared:``
is accepted for it with a DeprecatedKeyWarning).
"""
from __future__ import annotations

import difflib
import functools
import warnings
from itertools import pairwise
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import ConfigError
from .materials import MU0

__all__ = ["RigConfig", "PadParameters", "load_config", "config_from_dict", "default_config_path",
           "paper_config_path", "InductanceWarning", "DeprecatedKeyWarning", "resolve_data_path"]

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_DIR = PACKAGE_DIR.parent.parent
INDUCTANCE_TOLERANCE = 0.10  # relative disagreement that triggers InductanceWarning
DEPRECATED_PREFIX = "shared:"  # the former spelling of package: in data paths


class InductanceWarning(UserWarning):
    """A stated inductance disagrees with μ0 μr N² A_g / l."""


class DeprecatedKeyWarning(FutureWarning):
    """A configuration uses a spelling that still works but will be removed."""


def _config_dir() -> Path:
    """config/ of the source tree, or share/magbrake_sim/config of an installed package."""
    installed = (PACKAGE_DIR.parents[3] / "share" / "magbrake_sim" / "config"
                 if len(PACKAGE_DIR.parents) > 3 else REPO_DIR / "config")
    for candidate in (REPO_DIR / "config", installed):
        if (candidate / "default.yaml").exists():
            return candidate
    return REPO_DIR / "config"


def default_config_path() -> Path:
    return _config_dir() / "default.yaml"


def paper_config_path() -> Path:
    return _config_dir() / "paper_table2.yaml"


def resolve_data_path(value: str, base_dir: Path) -> Path:
    """Resolve a data path: ``package:<name>`` (magbrake_sim's bundled data) or relative to
    base_dir; ``shared:<name>`` is the deprecated spelling of ``package:<name>``."""
    for prefix in ("package:", DEPRECATED_PREFIX):
        if value.startswith(prefix):
            return PACKAGE_DIR / "data" / value[len(prefix):]
    path = Path(value)
    return path if path.is_absolute() else (base_dir / path)


Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
OptionalPositive = Optional[Positive]


class Strict(BaseModel):
    # Frozen: a configuration is a value (with_changes makes a new one), so the pads' parameters
    # and the sub-models built from it may share its parts.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True,
                              frozen=True)


class ThermalParameters(Strict):
    """Lumped thermal node of a winding: R(T) = R_20 (1 + α_Cu (T − 20 °C))."""

    enabled: bool = False
    resistance_temperature_coefficient_per_K: NonNegative = 0.00393  # copper
    heat_capacity_J_per_K: Positive = 2000.0
    thermal_resistance_K_per_W: Positive = 0.5
    ambient_temperature_C: float = 20.0
    initial_temperature_C: float = 20.0


class PadParameters(Strict):
    """Parameters of one pad (polar expansion) and its winding; per-pad overrides use the
    same keys."""

    resistance_ohm: Positive = 4.5  # Table 2, at 20 °C
    turns: Annotated[int, Field(ge=1)] = 95  # Table 2
    air_gap_area_m2: Positive = 0.0037  # Table 2 (one pole face)
    magnetic_path_length_m: Positive = 0.385  # Table 2
    inductance_H: Optional[Positive] = None  # stated inductance (Table 2: 1.2 H), checked
    mass_kg: Positive = 30.0
    inertia_kg_m2: Vector3 = [0.05, 0.08, 0.05]  # principal, about the centre of mass
    centre_of_mass_m: Vector3 = [0.0, 0.06, 0.0]  # from the face centre, pad frame
    face_length_m: Positive = 0.1233  # along the rail (x)
    face_width_m: Positive = 0.072  # across the rail (z)
    contact_points_m: Optional[list[Annotated[list[float],
                                    Field(min_length=2, max_length=2)]]] = None
    thermal: ThermalParameters = ThermalParameters()

    @field_validator("inertia_kg_m2")
    @classmethod
    def _inertia_positive(cls, v: list[float]) -> list[float]:
        if min(v) <= 0:
            raise ValueError(f"expected three positive principal inertias, found {v}")
        return v


class PadOverride(Strict):
    """Per-pad override: ``pad`` is the 1-based pad number; other keys as PadParameters."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)
    pad: Annotated[int, Field(ge=1)]


class PadsConfig(Strict):
    count: Annotated[int, Field(ge=1, le=1000)] = 10
    defaults: PadParameters = PadParameters()
    overrides: list[PadOverride] = []


class CircuitConfig(Strict):
    topology: Literal["parallel", "series"] = "parallel"
    ammeter_resistance_ohm: NonNegative = 0.125  # Table 2
    supply_resistance_ohm: NonNegative = 0.0
    mutual_inductance_H: float = 0.0  # between neighbouring pads (constant)
    current_limit_A: Optional[Positive] = None  # supply current limit (fold-back, see circuit.py)


class SupplyStep(Strict):
    t_s: NonNegative
    voltage_V: float


class SupplyConfig(Strict):
    profile: Literal["constant", "steps", "ramp", "csv"] = "constant"
    voltage_V: float = 24.0  # Table 2; for steps/ramp the initial value
    steps: list[SupplyStep] = []
    ramp_start_s: NonNegative = 0.0
    ramp_end_s: NonNegative = 0.0
    ramp_end_voltage_V: float = 24.0
    csv_file: Optional[str] = None  # columns t_s, voltage_V

    @model_validator(mode="after")
    def _check(self) -> "SupplyConfig":
        if self.profile == "steps":
            if not self.steps:
                raise ValueError("profile 'steps' expects a non-empty 'steps' list")
            times = [s.t_s for s in self.steps]
            if any(b <= a for a, b in pairwise(times)):
                raise ValueError(f"expected step times strictly increasing, found {times}")
        if self.profile == "ramp" and self.ramp_end_s <= self.ramp_start_s:
            raise ValueError(f"expected ramp_end_s > ramp_start_s, found {self.ramp_end_s} <= "
                             f"{self.ramp_start_s}")
        if self.profile == "csv" and not self.csv_file:
            raise ValueError("profile 'csv' expects 'csv_file'")
        return self


class LiteratureConfig(Strict):
    relative_permeability: Positive = 100.0  # Table 2


class LumpedConfig(Strict):
    relative_permeability: Positive = 100.0  # Table 2
    alpha: Annotated[float, Field(gt=1.0, le=10.0)] = 3.5  # paper: 3.4-3.6
    dispersed_gap_m: Positive = 0.35  # y2


class TableConfig(Strict):
    file: str = "default_inductance_table.csv"


class MagneticCircuitConfig(Strict):
    residual_gap_m: Positive = 2.0e-5
    pole_length_m: Positive = 0.1233  # along x; × pole width = A_g
    pole_width_m: Positive = 0.030
    pole_offset_m: Positive = 0.021  # pole centre from the pad's mid-plane (z)
    fringing_factor: NonNegative = 1.0
    core_length_m: Positive = 0.385  # Table 2's l, through the pad iron
    core_area_m2: Positive = 0.0037
    rail_length_m: Positive = 0.06  # across the rail head between the poles
    rail_area_m2: Positive = 0.0037
    leakage_permeance_H: Positive = 1.5e-6  # pole-to-pole through air [Wb/A]
    core_bh_file: str = "package:bh_m19_silicon_steel.csv"
    rail_bh_file: str = "package:bh_1018_carbon_steel.csv"
    # Beyond the tables (materials.EXTENSIONS): mu0 holds the last point's polarization;
    # saturation approaches B = mu0 H + B_s with the B_s [T] given per curve.
    bh_extension: Literal["mu0", "saturation"] = "mu0"
    core_saturation_polarization_T: OptionalPositive = None
    rail_saturation_polarization_T: OptionalPositive = None

    @model_validator(mode="after")
    def _saturation_given(self) -> "MagneticCircuitConfig":
        given = [self.core_saturation_polarization_T, self.rail_saturation_polarization_T]
        if self.bh_extension == "saturation" and None in given:
            raise ValueError("bh_extension 'saturation' needs core_saturation_polarization_T "
                             "and rail_saturation_polarization_T [T]")
        if self.bh_extension == "mu0" and given != [None, None]:
            raise ValueError("core/rail_saturation_polarization_T are used by bh_extension "
                             "'saturation' only")
        return self


GrowthRate = Optional[Annotated[float, Field(gt=1.0)]]


class FemPadConfig(Strict):
    """``electromagnetic.fem.pad``: the complete model's pad, the keys of
    :class:`magbrake_sim.fem.pad.PadGeometry` (which documents them). A key left out (or
    null) keeps PadGeometry's default, except ``turns`` and the pole sizes, which come from
    ``pads.defaults.turns`` and ``electromagnetic.magnetic_circuit`` unless given here."""

    pad_length_m: OptionalPositive = None
    pole_width_m: OptionalPositive = None
    slot_width_m: OptionalPositive = None
    pole_height_m: OptionalPositive = None
    yoke_height_m: OptionalPositive = None
    turns: OptionalPositive = None
    coil_thickness_m: OptionalPositive = None
    coil_clearance_m: Optional[NonNegative] = None
    rail_head_width_m: OptionalPositive = None
    rail_head_height_m: OptionalPositive = None
    rail_web_thickness_m: OptionalPositive = None
    rail_web_height_m: OptionalPositive = None
    rail_length_m: OptionalPositive = None
    air_margin_m: OptionalPositive = None
    enclosure_margin_m: OptionalPositive = None
    contact_gap_m: OptionalPositive = None
    pad_bh_csv: Optional[str] = None
    rail_bh_csv: Optional[str] = None
    pad_mu_r: OptionalPositive = None  # linear pad iron instead of the B-H curve
    rail_mu_r: OptionalPositive = None
    symmetry: Optional[Literal["quarter", "half", "full"]] = None
    min_size_m: OptionalPositive = None
    max_size_m: OptionalPositive = None
    growth_rate: GrowthRate = None


class FemMeshConfig(Strict):
    """``electromagnetic.fem.mesh``: the in-loop ``fem`` model's mesh (not the maps'); a key
    left out keeps the pad's value."""

    min_size_m: OptionalPositive = None
    max_size_m: OptionalPositive = None
    growth_rate: GrowthRate = None


class FemConfig(Strict):
    """``electromagnetic.fem``: the pad of the complete model (models ``flux_map`` and
    ``fem``), the in-loop model's mesh, and the options of
    :class:`magbrake_sim.fem.models.FemModel` (documented there; null keeps its default)."""

    pad: FemPadConfig = FemPadConfig()
    mesh: FemMeshConfig = FemMeshConfig()
    remesh_fraction: OptionalPositive = None
    reuse_rtol: Optional[NonNegative] = None
    pose_derivatives: Optional[Literal[True, False, "difference"]] = None
    fd_step_m: OptionalPositive = None
    rtol: OptionalPositive = None
    exact_inductance: Optional[bool] = None
    warm_remesh: Optional[bool] = None
    step_reuse_rtol: Optional[NonNegative] = None
    predictor: Optional[bool] = None
    compiled: Optional[bool] = None
    tangent_cg_rtol: OptionalPositive = None


class FluxMapConfig(Strict):
    """``electromagnetic.flux_map``: no options; the maps follow from ``electromagnetic.fem.pad``
    (their cache key)."""


class ElectromagneticConfig(Strict):
    # As config/default.yaml: the FEM maps of the default pad (shipped; a YAML that leaves out
    # electromagnetic.fem gets that pad, so no map is computed).
    model: str = "flux_map"
    literature: LiteratureConfig = LiteratureConfig()
    lumped: LumpedConfig = LumpedConfig()
    table: TableConfig = TableConfig()
    magnetic_circuit: MagneticCircuitConfig = MagneticCircuitConfig()
    fem: FemConfig = FemConfig()
    flux_map: FluxMapConfig = FluxMapConfig()


class ContactConfig(Strict):
    stiffness_N_per_m: Positive = 2.5e8  # per contact point
    damping_N_s_per_m: NonNegative = 8.0e4  # per contact point (≈ critical, 30 kg)


class FrictionConfig(Strict):
    """f(s): friction coefficient against sliding speed s [m/s] (paper's Fig. 10 shape)."""

    sliding_speed_m_s: list[float] = [0.0, 0.002, 0.01, 0.1, 1.0, 10.0]
    coefficient: list[float] = [0.0, 0.15, 0.25, 0.2, 0.15, 0.1]

    @model_validator(mode="after")
    def _check(self) -> "FrictionConfig":
        s, f = self.sliding_speed_m_s, self.coefficient
        if len(s) != len(f) or len(s) < 2:
            raise ValueError(f"expected equal-length tables of at least 2 points, found {len(s)} "
                             f"speeds and {len(f)} coefficients")
        if s[0] != 0.0 or f[0] != 0.0:
            raise ValueError("expected the table to start at (0, 0): no friction without sliding")
        if any(b <= a for a, b in pairwise(s)):
            raise ValueError(f"expected sliding_speed_m_s strictly increasing, found {s}")
        if any(c < 0 for c in f):
            raise ValueError(f"expected coefficients >= 0, found {f}")
        return self


class MechanicsConfig(Strict):
    gravity_m_s2: Vector3 = [0.0, -9.81, 0.0]  # the pad sits above the rail
    contact: ContactConfig = ContactConfig()
    friction: FrictionConfig = FrictionConfig()


class SequenceConfig(Strict):
    """Section 4's test: contact until the current is steady, force-controlled pull ramp until
    detachment, then release, dwell, repeat."""

    enabled: bool = True
    detachments: Annotated[int, Field(ge=0, le=100)] = 2
    contact_min_s: NonNegative = 0.05
    contact_max_s: Positive = 2.0
    steady_current_tolerance_per_s: Positive = 0.02  # |dI/dt| / I below this ends contact
    pull_rate_N_per_s: Positive = 40000.0
    pull_start_N: NonNegative = 0.0
    detachment_gap_m: Positive = 5.0e-4
    after_detachment: Literal["lift", "release"] = "lift"
    lift_gap_m: Positive = 0.01
    lift_stiffness_N_per_m: Positive = 2.0e6  # position servo of the actuator
    lift_damping_N_s_per_m: NonNegative = 4.0e4
    servo_bandwidth_rad_s: Positive = 40.0  # reference model of lift and lower moves
    lift_time_s: Positive = 0.25
    dwell_s: NonNegative = 0.3


class SimulationConfig(Strict):
    duration_s: Optional[Positive] = None  # None: until the sequence ends
    max_duration_s: Positive = 20.0
    # auto: compiled (the compiled package) where it applies, else stiff (the summary's
    # method_fallback says why)
    method: Literal["auto", "stiff", "fixed", "compiled"] = "auto"
    stiff_solver: Literal["Radau", "BDF", "LSODA"] = "Radau"
    rtol: Positive = 1e-5
    atol_current_A: Positive = 1e-6
    atol_position_m: Positive = 1e-8
    fixed_step_s: Positive = 5e-5
    output_interval_s: Positive = 5e-4
    # method compiled: pads with equal parameters and states are integrated once (exact for
    # identical pads in parallel; see compiled.groups.PadGroups). False integrates every pad.
    group_identical_pads: bool = True


class RigConfig(Strict):
    name: str = "rig"
    description: str = ""
    pads: PadsConfig = PadsConfig()
    circuit: CircuitConfig = CircuitConfig()
    supply: SupplyConfig = SupplyConfig()
    electromagnetic: ElectromagneticConfig = ElectromagneticConfig()
    mechanics: MechanicsConfig = MechanicsConfig()
    sequence: SequenceConfig = SequenceConfig()
    simulation: SimulationConfig = SimulationConfig()
    # Where the file lives (paths resolve against it); not a YAML key.
    source: Optional[str] = Field(default=None, exclude=True)

    def data_path(self, value: str) -> Path:
        return _data_path(value, self.source)

    def pad_parameters(self) -> list[PadParameters]:
        """The n pads' parameters: defaults with each override applied."""
        # Pads without an override share the (frozen) defaults, which keeps building a rig of
        # many pads cheap.
        default = self.pads.defaults
        pads = [default] * self.pads.count
        if not self.pads.overrides:
            return pads
        base = default.model_dump()
        merged: dict[int, dict] = {}
        for override in self.pads.overrides:
            values = override.model_dump(exclude={"pad"})
            merged[override.pad - 1] = _deep_merge(merged.get(override.pad - 1, base), values)
        for k, values in merged.items():
            pads[k] = PadParameters.model_validate(values)
        return pads

    def with_changes(self, **changes: Any) -> "RigConfig":
        """A copy with dotted-path changes, validated: ``with_changes(**{"pads.count": 3})``."""
        data = self.model_dump()
        for dotted, value in changes.items():
            node = data
            keys = dotted.split(".")
            for key in keys[:-1]:
                node = node[key]
            node[keys[-1]] = value
        return config_from_dict(data, source=self.source)


@functools.lru_cache(maxsize=256)
def _data_path(value: str, source: str | None) -> Path:
    """RigConfig.data_path: a function of the value and the (absolute) source alone."""
    return resolve_data_path(value, Path(source).parent if source else _config_dir())


def _deep_merge(base: dict, update: dict) -> dict:
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _allowed_keys(model: type[BaseModel], loc: tuple) -> list[str] | None:
    """Field names of the model at ``loc`` (for 'unknown key' messages); None if ``loc`` is
    not a path of ``model``."""
    current: Any = model
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = getattr(current, "model_fields", {}).get(part)
        if field is None:
            return None
        annotation = field.annotation
        # Unwrap Optional[...] and list[...] to the model inside.
        for _ in range(3):
            args = getattr(annotation, "__args__", None)
            if isinstance(annotation, type) and issubclass(annotation, BaseModel):
                break
            if args:
                annotation = next((a for a in args if a is not type(None)), annotation)
        current = annotation
    if isinstance(current, type) and issubclass(current, BaseModel):
        return list(current.model_fields)
    return None


def _format_errors(exc: ValidationError, where: str,
                   model: type[BaseModel] | None = None) -> str:
    """The errors of ``exc`` (validating ``model``, default RigConfig), one line each."""
    lines = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        path = ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in loc)
        path = path.replace(".[", "[")
        found = err.get("input")
        if err["type"] == "extra_forbidden":
            allowed = _allowed_keys(model or RigConfig, loc)
            hint = difflib.get_close_matches(str(loc[-1]), allowed or [], n=1)
            suggestion = f"; did you mean '{hint[0]}'?" if hint else ""
            listed = ("" if allowed is None else
                      f" (allowed: {', '.join(allowed)})" if allowed else " (takes no keys)")
            lines.append(f"{where}: {path}: unknown key{suggestion}{listed}")
            continue
        message = err["msg"]
        if message.startswith("Value error, "):
            message = message[len("Value error, "):]
        elif err["type"] == "finite_number":
            message = "expected a finite number"
        elif message.startswith("Input should be "):
            message = "expected " + message[len("Input should be "):]
        else:
            message = "expected " + message[0].lower() + message[1:]
        lines.append(f"{where}: {path or '(top level)'}: {message}, found {found!r}")
    return "\n".join(lines)


def _check_stated_inductance(cfg: RigConfig, where: str) -> None:
    mu_r = cfg.electromagnetic.literature.relative_permeability
    for k, pad in enumerate(cfg.pad_parameters()):
        if pad.inductance_H is None:
            continue
        formula = MU0 * mu_r * pad.turns**2 * pad.air_gap_area_m2 / pad.magnetic_path_length_m
        if abs(pad.inductance_H - formula) > INDUCTANCE_TOLERANCE * formula:
            warnings.warn(
                f"{where}: pad {k + 1}: stated inductance_H = {pad.inductance_H:g} H disagrees "
                f"with μ0 μr N² A_g / l = {formula:.4g} H (μr = {mu_r:g}) by "
                f"{abs(pad.inductance_H / formula - 1):.0%}", InductanceWarning, stacklevel=3)
            if cfg.pads.overrides == []:
                break  # identical pads: say it once


def config_from_dict(data: dict[str, Any], source: str | Path | None = None) -> RigConfig:
    """Validate a configuration given as a dict (as read from YAML)."""
    where = str(source) if source else "<configuration>"
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping at the top level, found "
                          f"{type(data).__name__}")
    try:
        # The source as an absolute path: data paths resolve against its folder, whatever the
        # working directory is later.
        cfg = RigConfig.model_validate({**data, "source": str(Path(source).resolve())
                                        if source else None})
        # Overrides are validated against the pad schema with the pad's own key path.
        for n, override in enumerate(cfg.pads.overrides):
            if override.pad > cfg.pads.count:
                raise ConfigError(f"{where}: pads.overrides[{n}].pad: expected a pad number "
                                  f"from 1 to {cfg.pads.count}, found {override.pad}")
            try:
                PadParameters.model_validate(_deep_merge(
                    cfg.pads.defaults.model_dump(), override.model_dump(exclude={"pad"})))
            except ValidationError as exc:
                raise ConfigError(_format_errors(exc, where, PadParameters).replace(
                    f"{where}: ", f"{where}: pads.overrides[{n}].")) from None
    except ValidationError as exc:
        raise ConfigError(_format_errors(exc, where)) from None
    _check_paths(cfg, where)
    _check_stated_inductance(cfg, where)
    return cfg


def _check_paths(cfg: RigConfig, where: str) -> None:
    em = cfg.electromagnetic
    checks = [("electromagnetic.magnetic_circuit.core_bh_file", em.magnetic_circuit.core_bh_file),
              ("electromagnetic.magnetic_circuit.rail_bh_file", em.magnetic_circuit.rail_bh_file)]
    if em.model == "table":
        checks.append(("electromagnetic.table.file", em.table.file))
    if cfg.supply.profile == "csv" and cfg.supply.csv_file:
        checks.append(("supply.csv_file", cfg.supply.csv_file))
    for key, value in checks:
        if value.startswith(DEPRECATED_PREFIX):
            name = value[len(DEPRECATED_PREFIX):]
            warnings.warn(f"{where}: {key}: '{value}' is deprecated, write 'package:{name}' "
                          "(the package's bundled copy, which it reads)", DeprecatedKeyWarning,
                          stacklevel=2)
        path = cfg.data_path(value)
        if not path.exists():
            raise ConfigError(f"{where}: {key}: expected an existing file, found '{value}' "
                              f"(looked for {path})")


def load_config(path: str | Path | None = None) -> RigConfig:
    """Read and validate a rig configuration (the default configuration when path is None)."""
    path = Path(path) if path is not None else default_config_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read configuration ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"{path}: not valid YAML{at}: {getattr(exc, 'problem', exc)}") from None
    return config_from_dict(data if data is not None else {}, source=path)
