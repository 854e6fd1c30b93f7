"""Scoring schemes: how well each candidate's predicted visibility matches the observation.

Every scheme reduces to a per-satellite table ``T`` (n_sat, 3) of the score earned when the
satellite is predicted invisible, diffracted or visible (columns 0, 1, 2). A candidate's score is
``Σ_s T[s, code(c, s)]``; with the two boolean matrices of :func:`visibility.predict_masks`
(``above_reduced`` A, ``above_full`` B, so that ``code = A + B``) this is

    score = Σ_s T[s, 0] + (T[:, 1] − T[:, 0]) @ A + (T[:, 2] − T[:, 1]) @ B     (A, B: (n_sat, n_cand))

two matrix-vector products, which is what makes scoring 5,000 candidates × 40 satellites cheap.

The schemes themselves are registered in :mod:`shadowmatch.core.match.schemes`; this module holds the arithmetic
they share.

**Discrete schemes** (Wang, Groves & Ziebart 2013, Figures 8–11; tabulated in docs/matching.md). Rows: the observation
class (not tracked / tracked, or not tracked / weak / strong, split at ``cn0_threshold_dbhz``),
columns: the prediction (invisible, diffracted, visible). SS22 and SS32 have no diffracted
prediction: their diffracted column repeats the invisible one, i.e. they use the plain boundary.
A tracked satellite without a C/N0 value counts as strong.

**Probabilistic scheme** (Ng, Zhang, Wen & Hsu, ION GNSS+ 2021): ``P_C/N0 = a0 + a1·c + a2·c²`` (the
probability that a signal of C/N0 ``c`` is line of sight, clipped to [p_floor, 1 − p_floor]);
``P_BB`` = P_max where predicted visible, P_min where not (diffracted: a configurable value, by
default P_min); ``P_LOS = P_BB·P_C/N0 + (1 − P_BB)(1 − P_C/N0)``; the candidate's score is
``Σ log P_LOS``, a log-likelihood. Satellites not tracked have no C/N0: the original method leaves
them out (``p_untracked=None``); given a value, they enter with ``P_C/N0 = p_untracked``.
The shipped coefficients (:func:`default_cn0_model`) were fitted on the smartLoc labels.
"""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from importlib import resources
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import InputError

__all__ = [
    "CN0Model",
    "default_cn0_model",
    "fit_cn0_model",
    "los_probability",
    "observation_classes",
    "prob_table",
    "scheme_matrix",
    "score_from_masks",
    "table_from_matrix",
    "temper",
]



MAX_SCORE = 1e6
"""Largest magnitude of a score-matrix entry: a candidate's score sums one entry per satellite, and the
sum must stay finite (and exact enough to compare) for any number of satellites."""
MAX_CN0_COEFFICIENT = 1e6
"""Largest magnitude of a C/N0-model coefficient: every term stays finite over 0–70 dB-Hz (70⁵ · 1e6 ≈ 2e15),
so P(LOS) is never ∞ − ∞ = NaN."""


def scheme_matrix(matrix: list[list[float]] | F64) -> F64:
    """A user's own score matrix as (n_obs_classes, 3) (the named schemes are in
    :mod:`shadowmatch.core.match.schemes`).

    A user matrix has 2 rows (not tracked, tracked) or 3 rows (not tracked, weak, strong) and 2
    columns (invisible, visible: the diffracted column then repeats the invisible one) or 3 columns
    (invisible, diffracted, visible). Values must be finite.
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] not in (2, 3) or m.shape[1] not in (2, 3):
        raise InputError(
            f"a score matrix must have 2 or 3 rows (observation: not tracked[/weak]/strong) and 2 or 3 "
            f"columns (prediction: invisible[/diffracted]/visible), got shape {m.shape}"
        )
    if not np.all(np.isfinite(m)) or np.any(np.abs(m) > MAX_SCORE):
        # finite but huge entries overflow once summed over the satellites (1e308 + 1e308 = inf)
        raise InputError(f"a score matrix must hold finite numbers within ±{MAX_SCORE:g}")
    if m.shape[1] == 2:
        m = np.stack([m[:, 0], m[:, 0], m[:, 1]], axis=1)
    return m


def observation_classes(tracked: NDArray[np.bool_], cn0_dbhz: F64, n_classes: int, threshold_dbhz: float) -> NDArray[np.int64]:
    """Observation class per satellite (n_sat,) int64.

    ``n_classes`` 2: 0 not tracked, 1 tracked. 3: 0 not tracked, 1 weak (C/N0 < threshold),
    2 strong (C/N0 ≥ threshold, or tracked without a C/N0).
    """
    t = np.asarray(tracked, dtype=bool)
    if n_classes == 2:
        return t.astype(np.int64)
    if n_classes != 3:
        raise InputError(f"a scheme has 2 or 3 observation classes, got {n_classes}")
    c = np.asarray(cn0_dbhz, dtype=np.float64)
    weak = t & np.isfinite(c) & (c < threshold_dbhz)
    return np.where(~t, 0, np.where(weak, 1, 2)).astype(np.int64)


def table_from_matrix(matrix: F64, obs_class: NDArray[np.int64]) -> F64:
    """The per-satellite score table (n_sat, 3): row ``obs_class[s]`` of the matrix."""
    return np.asarray(matrix, dtype=np.float64)[np.asarray(obs_class, dtype=np.int64)]


def score_from_masks(table: F64, above_reduced: NDArray[np.bool_], above_full: NDArray[np.bool_]) -> F64:
    """Candidate scores (n_cand,) float64 from the per-satellite table (n_sat, 3) and the two
    satellite-major (n_sat, n_cand) prediction masks (see the module docstring)."""
    t = np.asarray(table, dtype=np.float64)
    d1 = (t[:, 1] - t[:, 0]).astype(np.float32)
    d2 = (t[:, 2] - t[:, 1]).astype(np.float32)
    base = float(t[:, 0].sum())
    s = d2 @ above_full.astype(np.float32)
    if np.any(d1):
        s += d1 @ above_reduced.astype(np.float32)
    return s.astype(np.float64) + base


# --- the probabilistic scheme -------------------------------------------------------------------


class CN0Model(BaseModel):
    """P(LOS | C/N0[, elevation, constellation]), with its provenance.

    ``form='polynomial'`` (Ng et al. 2021): ``a0 + a1·c + a2·c² + …`` in the C/N0 ``c`` [dB-Hz], clipped to
    [p_floor, 1 − p_floor]. ``form='logistic'`` (what self-calibration fits): ``logit P = a0 + a1·c +
    el_coef_per_deg·el + constellation_offsets[constellation]``, clipped the same way. Elevation and
    constellation are ignored by the polynomial form, and default to no term when not given.
    """

    model_config = ConfigDict(extra="allow")

    form: Literal["polynomial", "logistic"] = "polynomial"
    coefficients: list[float] = Field(min_length=1, max_length=6, description="a0, a1, a2, … (c in dB-Hz)")
    el_coef_per_deg: float = Field(default=0.0, ge=-1.0, le=1.0, description="logistic: logit change per degree")
    constellation_offsets: dict[str, float] = Field(
        default_factory=dict, description="logistic: logit offset per constellation letter (G, R, E, C, J)")
    p_floor: float = Field(default=0.02, ge=0.0, lt=0.5)
    cn0_range_dbhz: tuple[float, float] = (0.0, 70.0)
    provenance: dict[str, Any] = Field(default_factory=dict)

    @field_validator("coefficients")
    @classmethod
    def _finite_coefficients(cls, v: list[float]) -> list[float]:
        if not all(math.isfinite(x) and abs(x) <= MAX_CN0_COEFFICIENT for x in v):
            raise ValueError(f"coefficients must be finite numbers within ±{MAX_CN0_COEFFICIENT:g}")
        return v

    @field_validator("cn0_range_dbhz")
    @classmethod
    def _range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not (math.isfinite(v[0]) and math.isfinite(v[1]) and v[0] <= v[1]):
            raise ValueError(f"cn0_range_dbhz must be two finite numbers, low ≤ high, got {list(v)}")
        return v

    @field_validator("constellation_offsets")
    @classmethod
    def _finite_offsets(cls, v: dict[str, float]) -> dict[str, float]:
        if not all(math.isfinite(x) and abs(x) <= 20.0 for x in v.values()):
            raise ValueError("constellation_offsets must be finite numbers within ±20")
        return v

    def p_los(self, cn0_dbhz: F64, el_deg: F64 | None = None, constellation: NDArray[np.str_] | None = None) -> F64:
        """P(LOS) for each C/N0 [dB-Hz] (NaN stays NaN); ``el_deg`` and ``constellation`` (same shape) feed the
        logistic form's terms."""
        c = np.clip(np.asarray(cn0_dbhz, dtype=np.float64), *self.cn0_range_dbhz)
        z = np.zeros_like(c)
        if self.form == "polynomial":
            for k, a in enumerate(self.coefficients):
                z = z + a * c**k
            return np.clip(z, self.p_floor, 1.0 - self.p_floor)
        for k, a in enumerate(self.coefficients):
            z = z + a * c**k
        if el_deg is not None and self.el_coef_per_deg:
            z = z + self.el_coef_per_deg * np.asarray(el_deg, dtype=np.float64)
        if constellation is not None and self.constellation_offsets:
            z = z + np.array([self.constellation_offsets.get(str(k), 0.0) for k in np.ravel(constellation)]
                             ).reshape(np.shape(constellation))
        return np.clip(1.0 / (1.0 + np.exp(-z)), self.p_floor, 1.0 - self.p_floor)

    def threshold_dbhz(self) -> float:
        """The C/N0 [dB-Hz] at which P(LOS) crosses 0.5 (a receiver-specific weak/strong split; the logistic
        form at 45° elevation and no constellation offset)."""
        c = np.linspace(self.cn0_range_dbhz[0], self.cn0_range_dbhz[1], 1401)
        p = self.p_los(c, np.full_like(c, 45.0))
        above = np.flatnonzero(p >= 0.5)
        return float(c[above[0]]) if len(above) else float(c[-1])


_DEFAULT: CN0Model | None = None


def default_cn0_model() -> CN0Model:
    """The shipped fit (``cn0_smartloc.json`` in this package): u-blox, Berlin (smartLoc)."""
    global _DEFAULT
    if _DEFAULT is None:
        text = resources.files("shadowmatch.core.match").joinpath("cn0_smartloc.json").read_text(encoding="utf-8")
        _DEFAULT = CN0Model.model_validate(json.loads(text))
    return _DEFAULT


def fit_cn0_model(
    cn0_dbhz: F64, is_los: NDArray[np.bool_], *, degree: int = 2, dataset: str = "user data", p_floor: float = 0.02
) -> CN0Model:
    """Least-squares polynomial fit of the LOS label (1 LOS, 0 NLOS) on C/N0 [dB-Hz] (Ng et al. 2021).

    ``cn0_dbhz``, ``is_los``: (n,) samples. Returns the model with provenance (dataset, n samples,
    LOS share, method, date, residual RMS, the C/N0 at which P(LOS) = 0.5).
    """
    c = np.asarray(cn0_dbhz, dtype=np.float64)
    y = np.asarray(is_los, dtype=np.float64)
    ok = np.isfinite(c)
    c, y = c[ok], y[ok]
    if len(c) < degree + 2:
        raise InputError(f"fitting P(LOS | C/N0) needs at least {degree + 2} labelled samples, got {len(c)}")
    if not 1 <= degree <= 5:
        raise InputError(f"polynomial degree must be in [1, 5], got {degree}")
    if y.min() == y.max():
        raise InputError("the labels must contain both LOS and NLOS samples")
    a = np.vander(c, degree + 1, increasing=True)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    rms = float(np.sqrt(np.mean((a @ coef - y) ** 2)))
    lo, hi = float(np.floor(c.min())), float(np.ceil(c.max()))
    model = CN0Model(
        coefficients=[float(v) for v in coef],
        p_floor=p_floor,
        cn0_range_dbhz=(lo, hi),
        provenance={},
    )
    p = model.p_los(c)
    ll = float(np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))
    model.provenance = {
        "dataset": dataset,
        "n_samples": len(c),
        "n_los": int(y.sum()),
        "n_nlos": int(len(y) - y.sum()),
        "method": f"least squares of the 0/1 LOS label on a degree-{degree} polynomial in C/N0 (Ng et al. 2021)",
        "fit_date": datetime.now(UTC).date().isoformat(),
        "residual_rms": round(rms, 4),
        "mean_log_likelihood": round(ll, 4),
        "cn0_at_p50_dbhz": round(model.threshold_dbhz(), 2),
    }
    return model


def temper(p: F64, weight: float) -> F64:
    """Probabilities with their log-odds scaled by ``weight`` (1: unchanged, 0: all ½): how much the C/N0
    evidence counts beside other terms of a likelihood."""
    if weight == 1.0:
        return p
    q = np.clip(np.asarray(p, dtype=np.float64), 1e-9, 1.0 - 1e-9)
    return np.asarray(1.0 / (1.0 + ((1.0 - q) / q) ** weight), dtype=np.float64)


def los_probability(
    cn0_dbhz: F64,
    tracked: NDArray[np.bool_],
    model: CN0Model,
    *,
    p_untracked: float | None = None,
    el_deg: F64 | None = None,
    constellation: NDArray[np.str_] | None = None,
) -> tuple[F64, NDArray[np.bool_]]:
    """P(LOS | observation) per satellite (n_sat,) — the model at the C/N0 of tracked satellites,
    ``p_untracked`` for untracked ones — and which satellites have one (n_sat,) bool."""
    c = np.asarray(cn0_dbhz, dtype=np.float64)
    t = np.asarray(tracked, dtype=bool)
    p = np.full(len(c), 0.5)
    has = t & np.isfinite(c)
    p[has] = model.p_los(c[has], None if el_deg is None else np.asarray(el_deg)[has],
                         None if constellation is None else np.asarray(constellation)[has])
    use = has.copy()
    if p_untracked is not None:
        if not 0.0 < p_untracked < 1.0:
            raise InputError(f"p_untracked must be in (0, 1), got {p_untracked}")
        p[~t] = p_untracked
        use |= ~t
    return p, use


def prob_table(
    cn0_dbhz: F64,
    tracked: NDArray[np.bool_],
    model: CN0Model,
    *,
    p_max: float = 0.85,
    p_min: float = 0.15,
    p_diffracted: float | None = None,
    p_untracked: float | None = None,
    el_deg: F64 | None = None,
    constellation: NDArray[np.str_] | None = None,
    weight: float = 1.0,
) -> tuple[F64, NDArray[np.bool_]]:
    """Per-satellite log-likelihood table (n_sat, 3) of the probabilistic scheme, and which
    satellites take part (n_sat,) bool (tracked ones with a C/N0, plus untracked ones when
    ``p_untracked`` is given).

    Column k holds ``log(P_BB[k]·P_C/N0 + (1 − P_BB[k])(1 − P_C/N0))`` with P_BB = (P_min,
    p_diffracted or P_min, P_max) for invisible, diffracted, visible. ``el_deg`` and ``constellation``
    (n_sat,) feed a logistic model's terms; ``weight`` tempers the C/N0 evidence (:func:`temper`).
    """
    if not (0.0 < p_min < p_max < 1.0):
        raise InputError(f"need 0 < P_min < P_max < 1, got P_min={p_min}, P_max={p_max}")
    pd = p_min if p_diffracted is None else p_diffracted
    c = np.asarray(cn0_dbhz, dtype=np.float64)
    t = np.asarray(tracked, dtype=bool)
    p, use = los_probability(c, t, model, p_untracked=p_untracked, el_deg=el_deg, constellation=constellation)
    p = temper(p, weight)
    bb = np.array([p_min, pd, p_max])
    plos = bb[None, :] * p[:, None] + (1.0 - bb[None, :]) * (1.0 - p[:, None])
    table = np.log(plos)
    table[~use] = 0.0
    return table, use

