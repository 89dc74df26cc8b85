"""Scenario files: one validated schema, checked once at the boundary.

A scenario YAML is parsed with ``yaml.safe_load`` (tags that construct objects are refused),
validated by the pydantic models below (unknown keys are errors, physical values must be
positive, positions must lie in the workspace), and turned into a frozen ``Scenario``.
Everything downstream takes plain typed values from it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    SerializeAsAny,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_serializer,
    model_validator,
)

from sourcetrack.errors import InputError, cut, echoed
from sourcetrack.hashing import content_hash


def _refuse_bool(value: Any) -> Any:
    """YAML reads ``yes``/``true`` as booleans, which pydantic would take as 1: not a number."""
    if isinstance(value, bool):
        raise ValueError(f"expected a number, got {str(value).lower()}")
    return value


NotBool = BeforeValidator(_refuse_bool)
PositiveFloat = Annotated[float, NotBool, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, NotBool, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, NotBool, Field(allow_inf_nan=False)]
Vec2 = tuple[FiniteFloat, FiniteFloat]


#: Validation context key: the data were validated by the parent process already.
VALIDATED_BY_PARENT = "validated_by_parent"

#: Largest plume (float32 frames held in memory by the solver and by every trial worker).
MAX_PLUME_GB = 4.0
#: Bounds that keep one small file from taking the machine (each refusal gives the estimate).
MAX_TRACKER_CELLS = 1_000_000  # a belief per cell, and per candidate for the kernel methods
MAX_SOLVER_CELLS = 20_000_000  # plume solver cells (about 160 MB per field copy)
MAX_UPDATES = 1_000_000  # tracker updates in one trial (the log holds 16 values per update)
MAX_SOLVER_UPDATES = 2e11  # cell updates of one plume solve (about 10 min on one core here)
SOLVER_UPDATES_PER_S = 3.5e8  # measured: scenario a, 1.0e8 updates in 0.28 s (bench_plume.py)
#: Tracker work of one trial: updates x belief cells x candidate cells, the cost of the
#: information gain. bench/scaling_results.json measures 0.04-1.4 ns per (cell x candidate)
#: for proposed, 0.08-2.8 ns for cimb and 0.6-22 ns for bessel; 1 ns is a middle figure.
TRACKER_S_PER_CELL_CANDIDATE = 1e-9
MAX_TRIAL_S = 3600.0  # estimated tracker time of one trial (the paper's trials take < 1 s)
#: Largest concentration a field may reach (float32, the stored type, overflows at 3.4e38).
MAX_CONCENTRATION = 1e30
#: Set (to anything but "" or "0") to lift the bounds above, for a machine that can take it.
NO_LIMITS_ENV = "SOURCETRACK_NO_LIMITS"


def count(n: float) -> str:
    """A count for an error line: with thousands separators, or in short form when huge."""
    if isinstance(n, int) and n >= 10**15:  # exact, and possibly beyond float
        digits = str(n)
        return f"{digits[0]}.{digits[1:3]}e+{len(digits) - 1}"
    return f"{n:,.0f}" if n < 1e15 else f"{n:.3g}"


def seconds(s: float) -> str:
    """An estimated duration for an error line: seconds, with hours or days when long."""
    if s > 1e100:
        return "over 1e+100 s"
    if s >= 86400:
        return f"about {s:.2g} s ({s / 86400:.2g} days)"
    if s >= 3600:
        return f"about {s:.2g} s ({s / 3600:.1f} h)"
    return f"about {s:.2g} s"


def trial_seconds(cells: float, candidates: float, updates: float) -> float:
    """Rough tracker time of one trial on one core (``TRACKER_S_PER_CELL_CANDIDATE``)."""
    work = cells * candidates  # exact ints: a huge workspace gives more than a float holds
    if work > 10**200:
        return math.inf
    return updates * float(work) * TRACKER_S_PER_CELL_CANDIDATE


def over_limit(value: float, limit: float) -> bool:
    """``value`` exceeds a resource bound, unless the bounds are lifted (``NO_LIMITS_ENV``)."""
    import os

    return value > limit and os.environ.get(NO_LIMITS_ENV, "") in ("", "0")


def limit_text(limit: str) -> str:
    """The bound, and how to lift it, for an error message."""
    return f"limit {limit}; {NO_LIMITS_ENV}=1 lifts it"


class Section(BaseModel):
    """Base of every scenario section (plug-ins' parameter models too): unknown keys are
    errors, values are frozen once validated."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class FieldError(ValueError):
    """A validation failure of one scenario field, named in dotted form (``plume.frames``)."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(message)


_Model = Section


def _plugin_registry(module: str, attribute: str) -> Any:
    """A plug-in registry (or its accessor), imported when validation first needs it: config
    sits below the plug-ins, and only validation consults them."""
    import importlib

    return getattr(importlib.import_module(module), attribute)


def _registered_name(name: str, module: str, registry: str) -> str:
    """``name`` if the plug-in registry ``module.registry`` has it (imported lazily: config sits
    below the plug-ins, and only validation needs them)."""
    reg = _plugin_registry(module, registry)
    if name not in reg.names():
        raise ValueError(f"unknown {reg.kind} {echoed(name)}; valid: {', '.join(reg.names())}")
    return name


def _without_none(handler: Any, model: BaseModel, names: tuple[str, ...]) -> dict[str, Any]:
    """The model's dump without the optional site fields left unset: a scenario that does not
    use them keeps its content keys (plume cache, trial keys) exactly as before they existed."""
    data = handler(model)
    for name in names:
        if data.get(name) is None:
            data.pop(name, None)
    return data


class LandFile(_Model):
    """Land from a GeoJSON file of (Multi)Polygons, in local metres unless ``crs`` is given."""

    geojson: str = Field(description="GeoJSON file of Polygon/MultiPolygon features, relative "
                         "to the scenario file")
    crs: str | None = Field(None, description="CRS of the coordinates (e.g. EPSG:4326); null: "
                            "local metres (x east, y north, the workspace frame)")
    origin: Vec2 | None = Field(None, description="the local origin in ``crs`` coordinates "
                                "(lon, lat for a geographic CRS); needed when crs is given")

    def path(self, base_dir: str) -> Path:
        return _relative_to(self.geojson, base_dir)


class LandFromCurrents(_Model):
    """Land where the current file (``flow.file``) has NaN velocity."""

    from_currents: Literal[True] = Field(description="true: land = the NaN cells of flow.file")


#: A polygon: a closed ring of (x, y) vertices in local metres (first vertex = last vertex).
Polygon = list[Vec2]
LandSpec = list[Polygon] | LandFile | LandFromCurrents


def _relative_to(name: str, base_dir: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else (Path(base_dir) / p).resolve()


class Workspace(_Model):
    """Rectangular workspace centred on the origin, the tracker's grid cell, and land."""

    size: tuple[PositiveFloat, PositiveFloat] = Field(description="m, (width east, height north)")
    cell: PositiveFloat = Field(5.0, description="m, tracker grid cell")
    land: LandSpec | None = Field(
        None, description="land: a list of polygons in local metres (each a closed ring of "
        "[x, y] vertices, the last equal to the first), {geojson: FILE}, or "
        "{from_currents: true}; null: open water (docs/site.md)")

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any) -> dict[str, Any]:
        return _without_none(handler, self, ("land",))

    @field_validator("land", mode="before")
    @classmethod
    def _land_form(cls, land: Any) -> Any:
        """Validate the one form ``land`` takes (its errors name the field plainly, not the
        union's every branch) and the closing rule of inline polygons."""
        if land is None or isinstance(land, LandFile | LandFromCurrents):
            return land
        if isinstance(land, dict) and "geojson" in land:
            return _validate_section(LandFile, land, "workspace.land")
        if isinstance(land, dict) and "from_currents" in land:
            return _validate_section(LandFromCurrents, land, "workspace.land")
        if not isinstance(land, list | tuple):
            raise FieldError("workspace.land", "expected a list of polygons, {geojson: FILE} "
                             f"or {{from_currents: true}}, got {cut(repr(land))}")
        if not land:
            raise FieldError("workspace.land", "is an empty list of polygons (leave it out for "
                             "open water)")
        from pydantic import TypeAdapter

        try:
            rings = TypeAdapter(list[Polygon]).validate_python(land)
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = ".".join(str(p) for p in err["loc"])
            raise FieldError(f"workspace.land.{loc}", f"{err['msg'][0].lower()}"
                             f"{err['msg'][1:]} (a polygon is a list of [x, y] vertices)"
                             ) from None
        from sourcetrack.site.geometry import check_polygon

        for i, ring in enumerate(rings):
            problem = check_polygon(ring)
            if problem:
                raise FieldError(f"workspace.land.{i}", problem)
        return rings

    @model_validator(mode="after")
    def _cells_fit(self) -> Workspace:
        for axis, length in zip("xy", self.size, strict=True):
            n = length / self.cell
            if abs(n - round(n)) > 1e-9 or round(n) < 3:
                raise ValueError(
                    f"size[{'xy'.index(axis)}]={length} must be a whole number (>= 3) of "
                    f"cells of {self.cell} m"
                )
        return self

    @property
    def half(self) -> tuple[float, float]:
        return self.size[0] / 2.0, self.size[1] / 2.0

    def contains(self, xy: tuple[float, float]) -> bool:
        hx, hy = self.half
        return -hx <= xy[0] <= hx and -hy <= xy[1] <= hy


class Source(_Model):
    position: Vec2 = Field(description="m, local frame")
    rate: PositiveFloat = Field(description="kg/s, total release rate into the mixed layer")


class Tidal(_Model):
    """A uniform tidal current: an ellipse of one constituent plus a steady residual.

    u(t) = R(orientation) · (major cos(ω t − phase), minor sin(ω t − phase)) + residual,
    ω = 2π / period, t the plume time (s, 0 when the source starts). A positive ``minor``
    turns anticlockwise."""

    major_m_s: NonNegFloat = Field(description="m/s, amplitude along the major axis")
    minor_m_s: FiniteFloat = Field(0.0, description="m/s, amplitude along the minor axis "
                                   "(signed: > 0 anticlockwise); |minor| <= major")
    orientation_deg: FiniteFloat = Field(0.0, description="deg, major axis anticlockwise from "
                                         "east (the direction of flood at phase 0)")
    period_s: PositiveFloat = Field(44712.0, description="s, M2 by default (12.42 h)")
    phase_deg: FiniteFloat = Field(0.0, description="deg, phase at t = 0 is −phase")
    residual_m_s: Vec2 = Field((0.0, 0.0), description="m/s, steady mean current")

    @model_validator(mode="after")
    def _ellipse(self) -> Tidal:
        if abs(self.minor_m_s) > self.major_m_s:
            raise FieldError("flow.tidal.minor_m_s", "must not exceed major_m_s in magnitude")
        if self.major_m_s <= 0 and math.hypot(*self.residual_m_s) <= 0:
            raise FieldError("flow.tidal", "has no current: major_m_s and residual_m_s are 0")
        return self

    def velocity_at(self, t_s: float) -> tuple[float, float]:
        """(u, v) in m/s at plume time ``t_s``."""
        arg = 2.0 * math.pi * t_s / self.period_s - math.radians(self.phase_deg)
        a, b = self.major_m_s * math.cos(arg), self.minor_m_s * math.sin(arg)
        th = math.radians(self.orientation_deg)
        return (math.cos(th) * a - math.sin(th) * b + self.residual_m_s[0],
                math.sin(th) * a + math.cos(th) * b + self.residual_m_s[1])

    @property
    def max_speed(self) -> float:
        return self.major_m_s + math.hypot(*self.residual_m_s)


class CurrentVariables(_Model):
    """Names in a current file; null: found by CF standard name (or usual names)."""

    u: str | None = Field(None, description="eastward velocity (standard name "
                          "eastward_sea_water_velocity)")
    v: str | None = Field(None, description="northward velocity (standard name "
                          "northward_sea_water_velocity)")
    x: str | None = Field(None, description="x / longitude coordinate")
    y: str | None = Field(None, description="y / latitude coordinate")
    time: str | None = Field(None, description="time coordinate (absent: a steady field)")


#: Names of the ways ``flow`` may give the current (exactly one of them).
FLOW_KINDS = ("velocity", "tidal", "file")
_FLOW_OPTIONAL = ("velocity", "tidal", "around_land", "file", "variables", "crs", "origin",
                  "start_time")


class Flow(_Model):
    """The current: exactly one of ``velocity`` (uniform, constant: the paper's), ``tidal``
    (uniform, varying in time) or ``file`` (a CF-netCDF field); ``around_land: potential``
    deflects a ``velocity`` or ``tidal`` far field around the land (docs/site.md)."""

    velocity: Vec2 | None = Field(None, description="m/s, where the water moves to (uniform; "
                                  "with around_land: the far field)")
    tidal: Tidal | None = Field(None, description="a uniform tidal ellipse plus residual")
    around_land: Literal["potential"] | None = Field(
        None, description="potential: the far field (velocity or tidal) deflected around the "
        "land by a potential-flow solve; null: the far field everywhere, land faces closed")
    file: str | None = Field(None, description="CF-netCDF current file, relative to the "
                             "scenario file")
    variables: CurrentVariables | None = Field(None, description="file: variable names")
    crs: str | None = Field(None, description="file: CRS of its x/y (e.g. EPSG:4326 for "
                            "lon/lat); null: local metres")
    origin: Vec2 | None = Field(None, description="file: the local origin in crs coordinates "
                                "(lon, lat for a geographic crs)")
    start_time: str | None = Field(None, description="file: the file time (ISO 8601) at plume "
                                   "time 0; null: its first time")

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any) -> dict[str, Any]:
        return _without_none(handler, self, _FLOW_OPTIONAL)

    @model_validator(mode="after")
    def _one_kind(self) -> Flow:
        given = [k for k in FLOW_KINDS if getattr(self, k) is not None]
        if len(given) != 1:
            raise FieldError("flow", f"needs exactly one of {', '.join(FLOW_KINDS)}"
                             + (f" (got {', '.join(given)})" if given else ""))
        if self.velocity is not None and math.hypot(*self.velocity) <= 0:
            raise FieldError("flow.velocity", "flow velocity must be non-zero (the trackers "
                             "need a direction)")
        if self.file is None:
            for k in ("variables", "crs", "origin", "start_time"):
                if getattr(self, k) is not None:
                    raise FieldError(f"flow.{k}", "only applies to flow.file")
        else:
            if self.around_land is not None:
                raise FieldError("flow.around_land", "does not apply to flow.file (the file's "
                                 "field is used as it is)")
            if self.crs is not None and self.origin is None:
                raise FieldError("flow.origin", "is needed with flow.crs (where the local "
                                 "frame's origin is)")
        return self

    @property
    def kind(self) -> str:
        """uniform, tidal, potential or file."""
        if self.file is not None:
            return "file"
        if self.around_land is not None:
            return "potential"
        return "uniform" if self.velocity is not None else "tidal"

    @property
    def is_uniform_constant(self) -> bool:
        """The paper's current: one velocity everywhere and always (``velocity`` holds it)."""
        return self.kind == "uniform"

    @property
    def speed(self) -> float:
        """m/s: the uniform speed, or a bound of the speed of a tidal far field (a file's or a
        potential flow's own bound is found when the field is built)."""
        if self.velocity is not None:
            return math.hypot(*self.velocity)
        if self.tidal is not None:
            return self.tidal.max_speed
        return 0.0

    def file_path(self, base_dir: str) -> Path | None:
        return None if self.file is None else _relative_to(self.file, base_dir)


#: The plume backend of a scenario whose ``plume`` section names none.
DEFAULT_PLUME_SOLVER = "fv"


class PlumeSettings(_Model):
    """What every plume backend's section has. Each backend (``sourcetrack.sim.backends``)
    declares its own model, a subclass adding its settings; ``Scenario.plume`` is validated by
    the model of the backend its ``solver`` names (a discriminated union over the registry), so a
    setting another backend would use is an error, not silently ignored."""

    solver: str = Field(DEFAULT_PLUME_SOLVER, description="plume backend: fv (our solver), "
                        "frames (imported ParaView/OpenFOAM frames), or any registered backend")
    eddy_diffusivity: PositiveFloat = Field(
        0.5, description="m²/s, horizontal turbulent diffusivity of the water (the fv solver's; "
        "Bessel's model takes it as its default)")
    molecular_diffusivity: NonNegFloat = Field(4.9e-10, description="m²/s (fluorescein)")
    duration: PositiveFloat = Field(600.0, description="s, simulated time")
    output_interval: PositiveFloat = Field(1.0, description="s, between stored frames")

    @property
    def diffusivity(self) -> float:
        return self.eddy_diffusivity + self.molecular_diffusivity

    def check(self, scenario: Scenario, trusted: bool) -> None:
        """Cross-checks against the rest of the scenario; raise ``FieldError`` naming the field.
        ``trusted``: the parent process validated these data already (skip filesystem checks,
        a dask worker may not see the parent's files)."""
        if self.output_interval > self.duration:
            raise FieldError("plume.output_interval", "is longer than plume.duration")


class VehicleSettings(_Model):
    """BlueBoat-class USV under ArduPilot guided mode (a kinematic stand-in)."""

    model: str = Field("blueboat", description="vehicle model, by registered name")
    cruise_speed: PositiveFloat = Field(2.0, description="m/s, ArduPilot Rover default")
    max_acceleration: PositiveFloat = Field(1.0, description="m/s²")
    max_turn_rate: PositiveFloat = Field(1.0, description="rad/s")
    drift_fraction: NonNegFloat = Field(0.1, description="share of the flow that moves the boat")
    drift_noise: NonNegFloat = Field(0.05, description="m/s, std of random wave motion")
    drift_correlation_time: PositiveFloat = Field(5.0, description="s, of the random motion")
    arming_delay: tuple[NonNegFloat, NonNegFloat] = Field(
        (5.0, 10.0), description="s, uniform range; the boat drifts while arming"
    )
    launch_plume_age: NonNegFloat = Field(
        90.0,
        description="s, plume age when the boat is launched (arming starts). The authors' plume "
        "clock starts with their simulator, before arming; the paper says the a-2 start was "
        "inside the plume when tracking began, which needs a plume >= 88 s old (README)",
    )
    arming_drift_fraction: NonNegFloat = Field(
        0.5, description="share of the flow the unpowered boat drifts with while arming"
    )
    time_step: PositiveFloat = Field(0.1, description="s, integration step")

    @field_validator("model")
    @classmethod
    def _registered(cls, v: str) -> str:
        return _registered_name(v, "sourcetrack.sim.vehicle", "_VEHICLES")

    @model_validator(mode="after")
    def _ordered(self) -> VehicleSettings:
        lo, hi = self.arming_delay
        if lo > hi:
            raise ValueError("arming_delay must be [min, max] with min <= max")
        return self


class Guidance(_Model):
    """When the tracker is asked for a new waypoint."""

    policy: str = Field(
        "every_update",
        description="every_update = re-plan on every tracker update (the authors' execute loop, "
        "source_loc.cpp); on_arrival = keep a waypoint until reached or timed out; or any "
        "registered policy",
    )
    acceptance_radius: PositiveFloat = Field(2.0, description="m, ArduPilot WP_RADIUS default")
    timeout: PositiveFloat = Field(60.0, description="s, re-select if not arrived by then")

    @field_validator("policy")
    @classmethod
    def _registered(cls, v: str) -> str:
        return _registered_name(v, "sourcetrack.session.guidance", "_GUIDANCE")


class SondeSettings(_Model):
    """The sonde. Every realism option defaults to the paper's ideal sonde (an instantaneous,
    exact point reading); a reading is formed in the order lag -> averaging -> noise
    (multiplicative, then additive) -> detection limit -> clip at 0 (sim/sonde.py)."""

    interval: PositiveFloat = Field(1.0, description="s, between probes / tracker updates")
    threshold: PositiveFloat = Field(0.1, description="kg/m³, hit when concentration >= this")
    noise_std: NonNegFloat = Field(
        0.0, description="kg/m³, std of additive Gaussian noise (0: none, the paper's sonde)"
    )
    sampling: Literal["nearest", "bilinear"] = Field(
        "nearest", description="nearest plume cell (a CFD cell value) or bilinear"
    )
    response_time: NonNegFloat = Field(
        0.0,
        description="s, time constant τ of a first-order sensor lag, dC/dt = (c - C)/τ "
        "(the 63 % step-response time T63; T90 = τ·ln 10 ≈ 2.3 τ). 0: an instantaneous "
        "sensor, the paper's sonde. In-situ optical sensors (fluorometers) are quoted at "
        "T63 of the order of 1 s, oxygen optodes at tens of seconds (Bittig & Körtzinger "
        "2017, Ocean Science 13:1-11)",
    )
    averaging: Literal["point", "path"] = Field(
        "point",
        description="point = the value at the probe time (the paper's sonde); path = the mean "
        "along the boat's path over the sampling interval before the probe (a sonde that "
        "integrates or averages between reports)",
    )
    noise_rel_std: NonNegFloat = Field(
        0.0,
        description="relative std of multiplicative noise: the reading times a lognormal "
        "factor of mean 1 and this std (0: none, the paper's sonde); fluorometer calibration "
        "and linearity errors are of the order of a few per cent of the reading",
    )
    detection_limit: NonNegFloat = Field(
        0.0,
        description="kg/m³, readings below it read 0 (0: none, the paper's sonde); a "
        "fluorometer's is set by its dark noise and the background fluorescence",
    )


class TrackerSettings(_Model):
    """Settings shared by every method, plus one section per registered method
    (``tracker.<method>``), each validated by that method's own parameter model."""

    model_config = ConfigDict(extra="allow", frozen=True, strict=False)

    candidate_window: Annotated[int, NotBool, Field(ge=1)] = Field(11, description="cells, odd")
    sci_mass: Annotated[float, NotBool, Field(gt=0, lt=1)] = Field(0.99, description="γ")
    sci_threshold: PositiveFloat = Field(10.0, description="m, τ")
    max_time: PositiveFloat = Field(600.0, description="s, a trial fails after this")
    min_hits: Annotated[int, NotBool, Field(ge=0)] = Field(
        0, description="hits needed before the SCI may stop a search (0: the paper's rule)"
    )
    update_mode: Literal["fixed_interval", "newest_probe"] = Field(
        "fixed_interval",
        description="fixed_interval = one update per probe, every sonde.interval; newest_probe "
        "= the authors' compute-bound loop: an update every compute_time on the newest probe, "
        "repeating it when no new probe has arrived",
    )
    compute_time: PositiveFloat = Field(
        0.2, description="s per update in update_mode newest_probe (the authors' is unknown)"
    )

    @field_validator("candidate_window")
    @classmethod
    def _odd(cls, v: int) -> int:
        if v % 2 != 1:
            raise ValueError("candidate_window must be odd")
        return v

    @model_validator(mode="before")
    @classmethod
    def _method_sections(cls, data: Any) -> Any:
        """Validate each ``tracker.<method>`` against the method's registered parameter model
        and fill in the defaults of every registered method that has parameters."""
        models = _plugin_registry("sourcetrack.trackers.base", "parameter_models")()
        return _plugin_sections(
            data, cls.model_fields, models, "tracker",
            "is neither a tracker setting nor a registered method with parameters "
            f"(methods with parameters: {', '.join(sorted(models)) or 'none'})")

    def params_for(self, method: str) -> Any:
        """The validated parameters of ``method`` (None for a method without parameters)."""
        return (self.__pydantic_extra__ or {}).get(method)


def _plugin_sections(data: Any, own_fields: Any, models: dict[str, type[BaseModel]],
                     section: str, unknown: str) -> Any:
    """``section.<name>`` for each registered plug-in with parameters: validated by its model,
    defaults filled in for the others; any other key not in ``own_fields`` is ``unknown``."""
    if not isinstance(data, dict):
        return data
    out = dict(data)
    for key, value in data.items():
        if key in own_fields:
            continue
        if key not in models:
            raise FieldError(f"{section}.{key}", unknown)
        out[key] = _validate_section(models[key], value, f"{section}.{key}")
    for name, model in models.items():
        out.setdefault(name, model())
    return out


def _validate_section(model: type[BaseModel], value: Any, where: str,
                      unknown: str = "is not a known field") -> BaseModel:
    if isinstance(value, model):
        return value
    if value is None:
        value = {}
    try:
        return model.model_validate(value)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        msg = {"extra_forbidden": unknown, "missing": "is required but missing"}.get(
            err["type"], err["msg"])
        raise FieldError(f"{where}.{loc}" if loc else where, msg) from None


#: ``search.explore`` value that explores nothing: the paper's search (the tracker from t = 0).
NO_EXPLORATION = "none"


class SearchSettings(_Model):
    """Behaviours composed around the tracker (docs/exploration.md): an exploration plan until
    the first hit, and re-acquisition by casting around the last hit after a spell without one.
    The defaults are the paper's search: no exploration, no re-acquisition. One section per
    registered behaviour (``search.<name>``) holds its geometry, validated by its own model."""

    model_config = ConfigDict(extra="allow", frozen=True, strict=False)

    explore: str = Field(
        NO_EXPLORATION, description="none (the paper), cast, lawnmower, spiral, or any "
        "registered behaviour: followed until the first above-threshold probe")
    reacquire_after: Annotated[float, NotBool, Field(gt=0, allow_inf_nan=False)] | None = Field(
        None, description="s without a hit after which the search casts around the last hit "
        "(search.cast geometry) until the next hit; null: never (the paper)")

    @field_validator("explore")
    @classmethod
    def _registered(cls, v: str) -> str:
        if v == NO_EXPLORATION:
            return v
        try:
            return _registered_name(v, "sourcetrack.session.behaviours.base", "_BEHAVIOURS")
        except ValueError as exc:
            raise ValueError(f"{exc}, or {NO_EXPLORATION}") from None

    @model_validator(mode="before")
    @classmethod
    def _behaviour_sections(cls, data: Any) -> Any:
        """Validate each ``search.<behaviour>`` by the behaviour's model; fill in the rest."""
        models = _plugin_registry("sourcetrack.session.behaviours.base", "behaviour_models")()
        return _plugin_sections(
            data, cls.model_fields, models, "search",
            "is neither a search setting nor a registered behaviour "
            f"(behaviours: {', '.join(sorted(models))})")

    @property
    def active(self) -> bool:
        """Anything beyond the paper's search configured?"""
        return self.explore != NO_EXPLORATION or self.reacquire_after is not None

    def params_for(self, behaviour: str) -> Any:
        return (self.__pydantic_extra__ or {}).get(behaviour)


class Scoring(_Model):
    """How a finished trial is scored against the true source (never seen by a tracker)."""

    localised_radius: PositiveFloat = Field(
        10.0, description="m, a success is 'localised' when its error is within this"
    )


class Study(_Model):
    methods: tuple[str, ...] = ("proposed", "cimb", "bessel")
    min_trials: Annotated[int, NotBool, Field(ge=1)] = 4
    min_successes: Annotated[int, NotBool, Field(ge=0)] = 3
    max_trials: Annotated[int, NotBool, Field(ge=1)] = 10
    seed: Annotated[int, NotBool, Field(ge=0)] = 0


class Scenario(_Model):
    # It names files (plumes, logs): letters, digits, '_' and '.', not starting with '.'.
    name: Annotated[str, Field(min_length=1, max_length=64,
                               pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.]*$")]
    workspace: Workspace
    source: Source
    flow: Flow
    plume: Annotated[SerializeAsAny[PlumeSettings],
                     Field(default_factory=dict, validate_default=True)]
    starts: Annotated[list[Vec2], Field(min_length=1)]
    vehicle: VehicleSettings = VehicleSettings()
    guidance: Guidance = Guidance()
    sonde: SondeSettings = SondeSettings()
    # A factory, not an instance: the default consults the method registry, which may load
    # plug-ins that import this module; that must not happen while it is being imported.
    tracker: TrackerSettings = Field(default_factory=TrackerSettings)
    search: SearchSettings = Field(default_factory=SearchSettings)
    scoring: Scoring = Scoring()
    study: Study = Study()
    # Directory the YAML was read from, for relative paths (not part of the content).
    base_dir: str = Field(".", exclude=True)

    @field_validator("plume", mode="before")
    @classmethod
    def _plume_backend(cls, value: Any) -> Any:
        """Validate ``plume`` with the settings model of the backend its ``solver`` names."""
        if isinstance(value, PlumeSettings) or not isinstance(value, dict):
            return value
        solver = value.get("solver", DEFAULT_PLUME_SOLVER)
        if not isinstance(solver, str):
            raise FieldError("plume.solver", f"expected a backend name, got {echoed(solver)}")
        try:
            _registered_name(solver, "sourcetrack.sim.backends", "_BACKENDS")
        except ValueError as exc:
            raise FieldError("plume.solver", str(exc)) from None
        model = _plugin_registry("sourcetrack.sim.backends", "settings_model")(solver)
        return _validate_section(model, value, "plume",
                                 unknown=f"is not a setting of the {solver!r} plume backend")

    @model_validator(mode="after")
    def _cross_checks(self, info: ValidationInfo) -> Scenario:
        ws = self.workspace
        if not ws.contains(self.source.position):
            raise FieldError("source.position", "is outside the workspace")
        for i, start in enumerate(self.starts):
            if not ws.contains(start):
                raise FieldError(f"starts.{i}", "is outside the workspace")
        nx, ny = (round(length / ws.cell) for length in ws.size)
        t = self.tracker
        interval = self.update_interval_s
        updates = t.max_time / interval
        # the candidate window is centred on the vehicle and clipped to the grid
        candidates = min(t.candidate_window, nx) * min(t.candidate_window, ny)
        if over_limit(nx * ny, MAX_TRACKER_CELLS):
            per_update = trial_seconds(nx * ny, candidates, 1)
            raise FieldError("workspace.cell", f"gives a {count(nx)} x {count(ny)} tracker grid "
                             f"({count(nx * ny)} cells, {seconds(per_update)} per tracker "
                             f"update on one core; {limit_text(f'{MAX_TRACKER_CELLS:,}')}): "
                             "use larger cells or a smaller workspace")
        if t.candidate_window > 2 * max(nx, ny) + 1:
            raise FieldError("tracker.candidate_window", f"is {t.candidate_window} cells, wider "
                              f"than twice the {max(nx, ny)}-cell grid (every cell would be a "
                              f"candidate: {seconds(trial_seconds(nx * ny, candidates, updates))} "
                              "of tracker work per trial on one core)")
        if over_limit(updates, MAX_UPDATES):
            raise FieldError("tracker.max_time", f"makes {updates:,.0f} tracker updates per trial "
                              f"at {interval:g} s each ("
                              f"{seconds(trial_seconds(nx * ny, candidates, updates))} per trial "
                              f"on one core; {limit_text(f'{MAX_UPDATES:,}')})")
        work_s = trial_seconds(nx * ny, candidates, updates)
        if over_limit(work_s, MAX_TRIAL_S):
            # name the factor furthest above the paper's (100 x 50 cells, 11 x 11, 600 updates)
            factors = {"workspace.cell": nx * ny / 5000, "tracker.candidate_window":
                       candidates / 121, "tracker.max_time": updates / 600}
            field = max(factors, key=factors.__getitem__)
            raise FieldError(field, f"makes {seconds(work_s)} of tracker work per trial on one "
                             "core "
                             f"({count(nx * ny)} cells x {count(candidates)} candidates x "
                             f"{count(updates)} updates; "
                             f"{limit_text(f'{MAX_TRIAL_S:g} s')})")
        trusted = bool((info.context or {}).get(VALIDATED_BY_PARENT))
        if not trusted:  # reads the site's files (a dask worker may not see them)
            from sourcetrack.site import SiteError, check_site

            try:
                check_site(self)
            except SiteError as exc:
                raise FieldError(exc.field, str(exc)) from None
        self.plume.check(self, trusted)
        return self

    # --- derived, public information -------------------------------------------------------
    @property
    def variants(self) -> list[str]:
        return [f"{self.name}-{i + 1}" for i in range(len(self.starts))]

    def start(self, k: int) -> tuple[float, float]:
        """Start position for 1-based start index ``k``."""
        if not 1 <= k <= len(self.starts):
            raise InputError(
                f"start index {k} is out of range (this scenario has starts 1..{len(self.starts)})",
                field="start",
            )
        return self.starts[k - 1]

    @property
    def update_interval_s(self) -> float:
        """Time between tracker updates: every probe, or the authors' compute-bound cycle."""
        t = self.tracker
        return self.sonde.interval if t.update_mode == "fixed_interval" else t.compute_time

    def resolved(self) -> dict[str, Any]:
        """The fully resolved configuration as plain JSON-able data (defaults filled in)."""
        return self.model_dump(mode="json")

    def content_key(self, *sections: str) -> str:
        """Hash of the named sections (all when none): what determines a derived artefact."""
        data = self.resolved()
        if sections:
            data = {k: data[k] for k in sections}
        return content_hash(data)


#: Most YAML nodes a scenario may expand to (aliases counted each time they are used): a
#: scenario has a few hundred; a "billion laughs" file of 1 KB would expand to 10^9.
MAX_YAML_NODES = 100_000


class _NoObjectsLoader(yaml.SafeLoader):
    """safe_load, plus: duplicate keys are errors (a silent override is a typo), and aliases may
    not expand the document beyond ``MAX_YAML_NODES`` nodes."""

    def construct_document(self, node: yaml.Node) -> Any:
        _check_expanded_size(node)
        return super().construct_document(node)


def _check_expanded_size(root: yaml.Node) -> None:
    """Count the nodes of the document with every alias expanded, in time linear in the
    distinct nodes (sizes are memoised per node), and refuse a document that is too large."""
    sizes: dict[int, int] = {}
    stack = [root]
    while stack:  # post-order without recursion (a deep document cannot overflow the stack)
        node = stack.pop()
        if id(node) in sizes:
            continue
        children = _children(node)
        if all(id(c) in sizes for c in children):
            sizes[id(node)] = 1 + sum(sizes[id(c)] for c in children)
            if sizes[id(node)] > MAX_YAML_NODES:
                mark = node.start_mark
                raise yaml.constructor.ConstructorError(
                    None, None, f"the document expands to more than {MAX_YAML_NODES} nodes "
                    "(aliases repeated too often)", mark)
            continue
        stack.append(node)
        stack.extend(c for c in children if id(c) not in sizes)


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _construct_mapping(loader: _NoObjectsLoader, node: yaml.MappingNode, deep: bool = False):
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_NoObjectsLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)

#: Longest whole number a scenario may spell out (Python refuses to read more than 4300 digits,
#: with a ValueError PyYAML does not turn into a YAML error).
MAX_INT_DIGITS = 400


def _construct_int(loader: _NoObjectsLoader, node: yaml.ScalarNode) -> int:
    digits = sum(ch.isdigit() for ch in str(node.value))
    if digits > MAX_INT_DIGITS:
        raise yaml.constructor.ConstructorError(
            None, None, f"a whole number of {digits} digits (at most {MAX_INT_DIGITS})",
            node.start_mark)
    return yaml.constructor.SafeConstructor.construct_yaml_int(loader, node)


_NoObjectsLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)


def _fmt_loc(loc: tuple[Any, ...]) -> str:
    return ".".join(str(p) for p in loc) or "(top level)"


def parse_scenario(data: Any, *, path: str = "<scenario>", base_dir: str = ".") -> Scenario:
    """Validate already-parsed YAML data; raise ``InputError`` naming file and field."""
    if data is None:
        raise InputError("the file is empty", path=path)
    if not isinstance(data, dict):
        raise InputError(
            f"the top level must be a mapping of sections, got {type(data).__name__}", path=path
        )
    try:
        return Scenario.model_validate({**data, "base_dir": base_dir})
    except ValidationError as exc:
        err = exc.errors()[0]
        ctx_err = (err.get("ctx") or {}).get("error")
        if isinstance(ctx_err, FieldError):
            raise InputError(str(ctx_err), path=path, field=ctx_err.field) from None
        loc = _fmt_loc(err["loc"])
        msg = err["msg"]
        if err["type"] == "missing":
            msg = "is required but missing"
        elif err["type"] == "extra_forbidden":
            msg = "is not a known field"
        else:
            msg = msg[0].lower() + msg[1:] if msg else msg
            if "input" in err and err["type"] != "value_error":
                msg += f" (got {echoed(err['input'])})"
        more = len(exc.errors()) - 1
        if more:
            msg += f" (and {more} more problem{'s' if more > 1 else ''})"
        raise InputError(msg, path=path, field=loc) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("no such file", path=str(path)) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a scenario file", path=str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot be read ({exc.__class__.__name__})", path=str(path)) from None
    try:
        data = yaml.load(text, Loader=_NoObjectsLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = (exc.problem or str(exc)).strip()
        raise InputError(f"YAML error at {where}{problem}", path=str(path)) from None
    except yaml.YAMLError as exc:
        raise InputError(f"YAML error: {str(exc).splitlines()[0]}", path=str(path)) from None
    return parse_scenario(data, path=str(path), base_dir=str(path.resolve().parent))


def parse_overrides(items: list[str], *, option: str = "--set") -> dict[str, Any]:
    """``["vehicle.launch_plume_age=10"]`` → ``{"vehicle.launch_plume_age": 10}`` (YAML values)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"expected FIELD=VALUE, got {item!r}", field=option)
        try:
            out[key.strip()] = yaml.load(value, Loader=_NoObjectsLoader)  # noqa: S506
        except yaml.MarkedYAMLError as exc:
            problem = (exc.problem or str(exc)).strip()
            raise InputError(f"cannot read the value in {echoed(item)}: {problem}",
                             field=option) from None
        except yaml.YAMLError:
            raise InputError(f"cannot read the value in {echoed(item)}", field=option) from None
    return out


def _unset_site_field(head: list[str], last: str) -> bool:
    """A site field left out of the dump because it is unset (``workspace.land``,
    ``flow.tidal``, ...): ``--set`` may still give it."""
    model = {("workspace",): Workspace, ("flow",): Flow}.get(tuple(head))
    return model is not None and last in model.model_fields


def with_overrides(scenario: Scenario, overrides: dict[str, Any], *, path: str) -> Scenario:
    """A copy of ``scenario`` with dotted fields replaced, validated again like the file.

    Setting ``plume.solver`` to another backend keeps the settings every backend shares and
    drops the old backend's own (``plume.resolution`` means nothing to ``frames``)."""
    if not overrides:
        return scenario
    data = scenario.resolved()
    solver = overrides.get("plume.solver", scenario.plume.solver)
    switched = solver != scenario.plume.solver
    if switched:
        # Another backend: keep what every backend shares, drop the old backend's own settings;
        # the new backend's settings may then be set (its model names any that are unknown).
        data["plume"] = {k: v for k, v in data["plume"].items() if k in PlumeSettings.model_fields}
    for dotted, value in overrides.items():
        node: Any = data
        *head, last = dotted.split(".")
        for k in head:
            if not isinstance(node, dict) or k not in node:
                raise InputError("is not a known field", path=path, field=f"--set {cut(dotted)}")
            node = node[k]
        new_setting = (switched and head == ["plume"]) or _unset_site_field(head, last)
        if not isinstance(node, dict) or (last not in node and not new_setting):
            raise InputError("is not a known field", path=path, field=f"--set {cut(dotted)}")
        node[last] = value
    return parse_scenario(data, path=path, base_dir=scenario.base_dir)
