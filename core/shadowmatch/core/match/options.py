"""What steers matching, in groups: where candidates are searched (:class:`SearchOptions`), how they are scored
(:class:`ScoringOptions`), 3D-mapping-aided ranging (:class:`RangingOptions`), the initial-fix prior
(:class:`PriorOptions`), the time filters (:class:`FilterOptions`), the fixes' uncertainty
(:class:`UncertaintyOptions`) and self-calibration and the height datum (:class:`CalibrationOptions`).
:class:`MatchConfig` holds one of each (``config.search.radius_m``, ``config.filter.kind``).

The CLI's flags, the server's JSON ``config`` and the client SDK also take the flat names (``radius_m``,
``filter``, ``p_untracked``…): :data:`FLAT_NAMES` maps each to its group and field, and ``MatchConfig(filter="grid")``,
``MatchConfig.model_validate({"radius_m": 20})`` and :meth:`MatchConfig.updated` accept them beside the nested
form. Angles [deg], distances [m], C/N0 [dB-Hz], speeds [m/s].
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from shadowmatch.core.errors import InputError
from shadowmatch.core.match.schemes import SCHEMES, Scorer, scorer_for
from shadowmatch.core.match.scoring import CN0Model, scheme_matrix

__all__ = [
    "FLAT_NAMES",
    "CalibrationOptions",
    "FilterOptions",
    "MatchConfig",
    "PriorOptions",
    "RangingOptions",
    "Scheme",
    "ScoringOptions",
    "SearchOptions",
    "UncertaintyOptions",
]

Scheme = str
"""A scoring scheme's name: a key of :data:`shadowmatch.core.match.schemes.SCHEMES`."""

_STRICT = ConfigDict(extra="forbid", validate_assignment=True)


class SearchOptions(BaseModel):
    """Where candidates are searched: about the initial fix, a circle or an ellipse across the street; and the
    antenna's height above the ground the candidates stand on."""

    model_config = _STRICT

    radius_m: float = Field(default=30.0, ge=1.0, le=500.0, description=(
        "search radius (across the street); with sigma_k the smallest radius"))
    sigma_k: float | None = Field(default=3.0, ge=0.5, le=10.0, description=(
        "size the search from the initial fix's covariance: radius = k·σ of its major axis, at least radius_m "
        "and at most max_radius_m (None: always radius_m)"))
    max_radius_m: float = Field(default=60.0, ge=1.0, le=500.0, description="largest search radius from the fix's σ")
    shape: Literal["circle", "street"] = "circle"
    along_radius_m: float | None = Field(
        default=None, ge=1.0, le=500.0, description="street search: half-length along the street (default radius/3)"
    )
    street_axis: Literal["auto", "skymask", "covariance"] = Field(
        default="auto", description="where the street axis comes from ('auto': covariance if anisotropic, else skymask)"
    )
    street_azimuth_deg: float | None = Field(default=None, ge=0.0, lt=360.0, description="a known street axis")
    max_tiles: int = Field(default=64, ge=1, le=4096)
    uncovered_cells: bool = Field(default=True, description=(
        "the cells of tiles the archive does not hold are candidates too, with the search area's average sky: "
        "the receiver may be outside the model's coverage, where the fix is the conventional one (False: only "
        "covered cells, so that every fix is a shadow-matching fix, even one forced to the archive's edge)"))
    antenna_height_m: float | None = Field(default=None, ge=0.0, le=10.0, description=(
        "antenna height above ground [m]; None: the archive's grid height, or 1.8 m for motion='drive' (a car "
        "roof); boundaries are re-evaluated at this height from the tiles' edges"))

    def radius_for(self, cov_en_m2: object | None) -> float:
        """The search radius [m] for an initial fix with this east/north covariance [m²] (or None)."""
        if self.sigma_k is None or cov_en_m2 is None:
            return self.radius_m
        import numpy as np

        c = np.asarray(cov_en_m2, dtype=np.float64)
        if c.shape != (2, 2) or not np.all(np.isfinite(c)):
            return self.radius_m
        s_major = float(np.sqrt(max(0.0, np.linalg.eigvalsh(0.5 * (c + c.T))[-1])))
        return float(min(max(self.radius_m, self.sigma_k * s_major), max(self.radius_m, self.max_radius_m)))

    def along_extent_m(self, radius_m: float | None = None) -> float:
        """Half-length of a street search along the street [m] (``along_radius_m``, default radius/3)."""
        r = self.radius_m if radius_m is None else radius_m
        return self.along_radius_m if self.along_radius_m is not None else r / 3.0

    def reach_m(self, radius_m: float | None = None) -> float:
        """How far from the search origin candidates can lie [m]: what a client must have cached."""
        r = self.radius_m if radius_m is None else radius_m
        return max(r, self.along_extent_m(r)) if self.shape == "street" else r


class ScoringOptions(BaseModel):
    """How each candidate is scored against the observation (:mod:`shadowmatch.core.match.schemes`), including
    the Gauss–Newton variant's iteration (``scheme='gn'``, Ng et al. 2021)."""

    model_config = _STRICT

    scheme: Scheme = Field(default="prob", description="scoring scheme (see shadowmatch.core.match.schemes.SCHEMES)")
    score_matrix: list[list[float]] | None = Field(
        default=None,
        description="own discrete matrix (rows: not tracked[/weak]/strong, cols: invisible[/diffracted]/visible); "
        "overrides the scheme's table (not with 'prob'/'gn')",
    )
    cn0_threshold_dbhz: float | Literal["auto"] = Field(
        default=40.0, description="weak/strong split; 'auto': median C/N0 of the epoch's tracked satellites"
    )
    elevation_mask_deg: float = Field(default=10.0, ge=0.0, le=60.0)
    diffraction_el_deg: float = Field(default=3.0, ge=0.0, le=20.0)
    diffraction_az_deg: float = Field(default=3.0, ge=0.0, le=20.0)
    estimator: Literal["auto", "top_mean", "weighted", "max"] = Field(
        default="auto", description="'auto': top_mean for discrete schemes, weighted for prob/gn"
    )
    top_tolerance: float = Field(default=1e-6, ge=0.0, le=100.0, description="scores this close to the top tie")
    score_temperature: float = Field(
        default=1.0, gt=0.0, le=100.0, description="discrete schemes: log-likelihood = temperature · score"
    )
    # probabilistic scheme (Ng et al. 2021)
    cn0_model: CN0Model | None = Field(default=None, description="P(LOS | C/N0); default: the shipped smartLoc fit")
    p_max: float = Field(default=0.85, gt=0.5, lt=1.0, description="P_BB where predicted LOS")
    p_min: float = Field(default=0.15, gt=0.0, lt=0.5, description="P_BB where predicted blocked")
    p_diffracted: float | None = Field(default=None, gt=0.0, lt=1.0, description="P_BB in the diffraction zone")
    p_untracked: float | None = Field(
        default=0.1, gt=0.0, lt=1.0,
        description="P_C/N0 of untracked satellites (None: leave them out, as Ng et al. did)",
    )
    shadow_weight: float = Field(default=1.0, ge=0.0, le=10.0, description=(
        "weight of the C/N0 (shadow-matching) evidence beside the ranging term: its log-odds are scaled by it"))
    min_satellites: int = Field(default=4, ge=1, le=100, description="usable satellites needed for a fix")
    # the Gauss–Newton variant
    gn_alpha_per_deg: float = Field(default=0.3, gt=0.0, le=10.0, description="tanh steepness α [1/deg]")
    gn_max_iter: int = Field(default=20, ge=1, le=200)
    gn_start: Literal["initial", "candidate"] = Field(default="initial", description="start of the iteration")

    @field_validator("scheme", mode="before")
    @classmethod
    def _scheme(cls, v: object) -> object:
        name = v.lower() if isinstance(v, str) else v  # 'SS33' as in the paper, 'ss33' as registered
        if name not in SCHEMES:
            raise ValueError(f"unknown scoring scheme {v!r}; valid: {', '.join(SCHEMES)}")
        return name

    @field_validator("cn0_threshold_dbhz")
    @classmethod
    def _thr(cls, v: float | str) -> float | str:
        if isinstance(v, float | int) and not (0.0 <= float(v) <= 70.0):
            raise ValueError(f"cn0_threshold_dbhz must be in [0, 70] dB-Hz or 'auto', got {v}")
        return v

    @model_validator(mode="after")
    def _check_scoring(self) -> ScoringOptions:
        SCHEMES[self.scheme].check(self)
        if self.score_matrix is not None:
            try:
                scheme_matrix(self.score_matrix)
            except InputError as exc:
                raise ValueError(str(exc)) from None
        if self.p_min >= self.p_max:
            raise ValueError("p_min must be below p_max")
        return self

    @property
    def scorer(self) -> Scorer:
        """The scheme's :class:`~shadowmatch.core.match.schemes.Scorer` (an own matrix: a discrete 'custom')."""
        return scorer_for(self.scheme, self.score_matrix)

    @property
    def is_probabilistic(self) -> bool:
        return SCHEMES[self.scheme].probabilistic

    def resolved_estimator(self) -> Literal["top_mean", "weighted", "max"]:
        if self.estimator != "auto":
            return self.estimator
        return "weighted" if self.is_probabilistic else "top_mean"

    @property
    def scheme_label(self) -> str:
        """The scheme's name in results ('custom' for an own score matrix)."""
        return self.scheme if self.score_matrix is None else "custom"


class RangingOptions(BaseModel):
    """3D-mapping-aided ranging (:mod:`shadowmatch.core.match.ranging`)."""

    model_config = _STRICT

    mode: Literal["auto", "off"] = Field(
        default="auto", description="'auto': add the pseudorange likelihood wherever corrected pseudoranges exist")
    pr_sigma0_m: float = Field(default=0.5, gt=0.0, le=100.0, description="LOS pseudorange σ at zenith, strong signal")
    pr_cn0_ref_dbhz: float = Field(default=45.0, ge=0.0, le=70.0, description="C/N0 above which σ is not inflated")
    nlos_delay_m: float = Field(default=40.0, gt=0.0, le=1000.0, description="mean NLOS excess delay λ [m]")
    pr_sigma_factors: dict[str, float] = Field(default_factory=lambda: {"R": 1.5}, description=(
        "σ factor per constellation letter (GLONASS: FDMA inter-channel biases; self-calibration learns them)"))

    @field_validator("pr_sigma_factors")
    @classmethod
    def _factors(cls, v: dict[str, float]) -> dict[str, float]:
        for k, x in v.items():
            if k not in "GRECJSI" or len(k) != 1 or not (math.isfinite(x) and 0.1 <= x <= 100.0):
                raise ValueError(f"pr_sigma_factors: constellation letters G R E C J S I with factors in "
                                 f"[0.1, 100], got {k!r}: {x}")
        return v


class PriorOptions(BaseModel):
    """The initial fix as a Gaussian prior over the candidates (its along-street information)."""

    model_config = _STRICT

    mode: Literal["none", "initial"] = Field(
        default="none", description="'initial': multiply by a Gaussian about the initial fix (along-street info)"
    )
    across_sigma_m: float = Field(default=15.0, gt=0.0, le=1000.0)
    along_sigma_m: float = Field(default=5.0, gt=0.0, le=1000.0)


class FilterOptions(BaseModel):
    """Filtering over epochs (:mod:`shadowmatch.core.match.filters`)."""

    model_config = _STRICT

    kind: Literal["none", "grid", "particle", "smoother"] = Field(default="smoother", description=(
        "over several epochs (match_epochs, batch requests): 'smoother' forward–backward grid smoother "
        "(the default), 'grid'/'particle' causal filters (what a real-time receiver can run), 'none' each "
        "epoch alone; a single epoch is always matched alone"))
    motion: Literal["static", "walk", "drive"] = Field(default="walk", description="filter motion model")
    speed_sigma_mps: float | None = Field(
        default=None, ge=0.0, le=100.0, description="random-walk speed σ (default: static 0.05, walk 1.5, drive 8)"
    )
    n_particles: int = Field(default=2000, ge=50, le=100_000)
    reset_gap_s: float = Field(default=30.0, gt=0.0, le=86400.0, allow_inf_nan=False,
                               description="restart the filter after a longer gap")
    use_initial: bool = Field(
        default=True,
        description="filters: also update with the initial fix as a Gaussian measurement (its along-street "
        "information; covariance from the fix, else the prior's along/across σ)",
    )
    outlier_prob: float = Field(default=0.01, gt=0.0, lt=0.5, description=(
        "probability per epoch that the receiver is anywhere in the search area rather than where the filter "
        "predicts: how a filter detects and leaves a wrong mode"))
    error_corr_s: float | None = Field(default=None, ge=0.0, le=3600.0, description=(
        "correlation time of the errors of successive epochs [s] (model errors, multipath): in the filters "
        "and the smoother an epoch's log-likelihood counts 1 − exp(−Δt/τ), Δt the interval to its nearest "
        "neighbour (0 s: every epoch counts fully). None: 10 s for the smoother (0.095 at 1 Hz), 5 s for the "
        "causal grid and particle filters, whose memory costs them lag where the smoother has the future"))
    seed: int = Field(default=0, ge=0, le=2**63 - 1, description="random seed of the particle filter")

    def error_corr_time_s(self) -> float:
        """The correlation time τ [s] in use (``error_corr_s``, else the filter's default)."""
        if self.error_corr_s is not None:
            return self.error_corr_s
        return 10.0 if self.kind in ("smoother", "none") else 5.0

    def epoch_weight(self, interval_s: float | None) -> float:
        """The weight of an epoch's log-likelihood for an interval [s] to its neighbour (None: alone, 1)."""
        tau = self.error_corr_time_s()
        if interval_s is None or tau == 0.0:
            return 1.0
        return float(-math.expm1(-max(interval_s, 1e-3) / tau))

    def speed_sigma(self) -> float:
        if self.speed_sigma_mps is not None:
            return self.speed_sigma_mps
        return {"static": 0.05, "walk": 1.5, "drive": 8.0}[self.motion]


class UncertaintyOptions(BaseModel):
    """What the fixes' covariances hold beyond the likelihood's own spread."""

    model_config = _STRICT

    sigma_floor_m: float = Field(default=1.0, ge=0.0, le=100.0, description=(
        "σ per axis added to every fix's covariance [m]: the errors the likelihood does not see (biased "
        "line-of-sight ranges, model errors), so that the 95 % radius holds the truth 95 % of the time"))


class CalibrationOptions(BaseModel):
    """Self-calibration of the receiver model (:mod:`shadowmatch.core.match.calibration`) and the height datum
    (:mod:`shadowmatch.core.match.datum`)."""

    model_config = _STRICT

    mode: Literal["auto", "off"] = Field(default="auto", description=(
        "'auto': batches of at least 30 epochs with pseudoranges self-calibrate the receiver model first "
        "(unless cn0_model is given)"))
    height_offset_m: float | None = Field(
        default=None, ge=-200.0, le=200.0, allow_inf_nan=False, description=(
            "added to candidate heights (model datum → ellipsoidal) [m]; None: automatic — the archive's "
            "recorded offset, else the EGM96 geoid for its datum, refined from the data by self-calibration"))


_GROUPS: dict[str, type[BaseModel]] = {
    "search": SearchOptions, "scoring": ScoringOptions, "ranging": RangingOptions, "prior": PriorOptions,
    "filter": FilterOptions, "uncertainty": UncertaintyOptions, "calibration": CalibrationOptions,
}
_RENAMED = {  # flat name → (group, field) where the field's name in its group differs
    "search": ("search", "shape"), "search_sigma_k": ("search", "sigma_k"),
    "ranging": ("ranging", "mode"), "prior": ("prior", "mode"), "prior_across_sigma_m": ("prior", "across_sigma_m"),
    "prior_along_sigma_m": ("prior", "along_sigma_m"), "filter": ("filter", "kind"),
    "filter_reset_gap_s": ("filter", "reset_gap_s"), "filter_use_initial": ("filter", "use_initial"),
    "filter_outlier_prob": ("filter", "outlier_prob"), "filter_error_corr_s": ("filter", "error_corr_s"),
    "calibrate": ("calibration", "mode"),
}
FLAT_NAMES: dict[str, tuple[str, str]] = {
    **{f: (g, f) for g, model in _GROUPS.items() for f in model.model_fields
       if f not in {field for grp, field in _RENAMED.values() if grp == g}},
    **_RENAMED,
}
"""Every flat option name (the CLI's flags, the JSON ``config``'s keys) → (group, field)."""


def _nest(data: dict[str, Any]) -> dict[str, Any]:
    """Flat names in ``data`` moved into their groups (a group given whole stays as it is; a flat name that
    collides with a group's name is flat when its value is not a mapping or an options object)."""
    out: dict[str, Any] = {}
    flat: dict[str, dict[str, Any]] = {}
    for k, v in data.items():
        if k in _GROUPS and (isinstance(v, dict | BaseModel) or k not in FLAT_NAMES):
            out[k] = v
        elif k in FLAT_NAMES:
            g, f = FLAT_NAMES[k]
            flat.setdefault(g, {})[f] = v
        else:
            out[k] = v  # unknown: extra="forbid" names it
    for g, fields in flat.items():
        given = out.get(g)
        base = given.model_dump() if isinstance(given, BaseModel) else dict(given or {})
        dup = sorted(set(base) & set(fields))
        if dup and given is not None:
            raise ValueError(f"{g}: {', '.join(dup)} given both flat and in the group")
        out[g] = {**base, **fields}
    return out


def _flat_names_in_schema(schema: dict[str, Any]) -> None:
    """The JSON schema (OpenAPI's too) lists the flat names beside the groups: a flat name that is also a group's
    name (``search``, ``filter``, ``prior``, ``ranging``) takes either."""
    props = schema.setdefault("properties", {})
    for flat, (g, f) in FLAT_NAMES.items():
        field = _GROUPS[g].model_json_schema()["properties"][f]
        if "$ref" in str(field):  # a nested model's schema: its group's entry describes it
            field = {"description": field.get("description", "")}
        alias = {**field, "description": f"flat name of {g}.{f}" + (f": {field['description']}"
                                                                     if field.get("description") else "")}
        props[flat] = {"anyOf": [props[flat], alias]} if flat in props else alias


class MatchConfig(BaseModel):
    """Everything that steers matching, one options object per group (see the module docstring): ``search``,
    ``scoring``, ``ranging``, ``prior``, ``filter``, ``uncertainty``, ``calibration``. Built from nested
    groups, from the flat names of :data:`FLAT_NAMES`, or from both."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, json_schema_extra=_flat_names_in_schema)

    search: SearchOptions = Field(default_factory=SearchOptions)
    scoring: ScoringOptions = Field(default_factory=ScoringOptions)
    ranging: RangingOptions = Field(default_factory=RangingOptions)
    prior: PriorOptions = Field(default_factory=PriorOptions)
    filter: FilterOptions = Field(default_factory=FilterOptions)
    uncertainty: UncertaintyOptions = Field(default_factory=UncertaintyOptions)
    calibration: CalibrationOptions = Field(default_factory=CalibrationOptions)

    def __init__(self, /, **data: Any) -> None:
        """Groups by name (``search=SearchOptions(...)`` or a dict) and/or flat names (``radius_m=20``)."""
        super().__init__(**data)

    @model_validator(mode="before")
    @classmethod
    def _flat_names(cls, data: Any) -> Any:
        return _nest(data) if isinstance(data, dict) else data

    def updated(self, **changes: Any) -> MatchConfig:
        """A copy with ``changes`` (flat names or whole groups) applied and validated."""
        nested = _nest(changes)
        update: dict[str, BaseModel] = {}
        for g, v in nested.items():
            if g not in _GROUPS:
                raise ValueError(f"unknown option {g!r}")
            if isinstance(v, BaseModel):
                update[g] = v
            else:
                cur: BaseModel = getattr(self, g)
                update[g] = _GROUPS[g].model_validate({**cur.model_dump(exclude_unset=True), **v})
                update[g].__pydantic_fields_set__ |= cur.model_fields_set
        return self.model_copy(update=update)

    def flat(self) -> dict[str, Any]:
        """Every option by its flat name (what the CLI and the JSON ``config`` call it)."""
        return {k: getattr(getattr(self, g), f) for k, (g, f) in FLAT_NAMES.items()}

    def antenna_height_m(self) -> float | None:
        """The antenna height above ground [m] to match at (None: the archive's grid height)."""
        if self.search.antenna_height_m is not None:
            return self.search.antenna_height_m
        return 1.8 if self.filter.motion == "drive" else None
