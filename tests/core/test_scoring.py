"""Scoring schemes: the four matrices of Wang, Groves & Ziebart (2013, Figures 8–11), user matrices, the probabilistic scheme."""

from __future__ import annotations

import numpy as np
import pytest

from shadowmatch.core.errors import InputError
from shadowmatch.core.match.options import MatchConfig
from shadowmatch.core.match.schemes import SCHEMES, DiscreteScheme
from shadowmatch.core.match.scoring import (
    CN0Model,
    default_cn0_model,
    fit_cn0_model,
    observation_classes,
    prob_table,
    scheme_matrix,
    score_from_masks,
    table_from_matrix,
)

# Wang, Groves & Ziebart 2013, Figures 8–11 (docs/matching.md), rows: observation, columns: invisible, diffracted, visible ("–" = no diffracted column)
PAPER_TABLES = {
    "ss22": [[1, None, 0], [0, None, 1]],
    "ss23": [[1, 0.5, 0], [0, 0.5, 1]],
    "ss32": [[1, None, 0], [0.5, None, 0.5], [0, None, 1]],
    "ss33": [[1, 1, -1], [0, 2, 0], [-1, 1, 1]],
}


@pytest.mark.parametrize("name", list(PAPER_TABLES))
def test_scheme_matrices_pinned(name: str) -> None:
    s = SCHEMES[name]
    assert isinstance(s, DiscreteScheme) and not s.probabilistic
    m = s.array()
    want = PAPER_TABLES[name]
    assert m.shape == (len(want), 3)
    for row, wrow in zip(m, want, strict=True):
        assert row[0] == wrow[0] and row[2] == wrow[2]
        # schemes without a diffracted prediction use the plain boundary: diffracted counts as invisible
        assert row[1] == (wrow[1] if wrow[1] is not None else wrow[0])
    assert SCHEMES[name].uses_diffraction == (name in ("ss23", "ss33"))


def test_observation_classes_threshold() -> None:
    tracked = np.array([False, True, True, True, True])
    cn0 = np.array([np.nan, 39.9, 40.0, 45.0, np.nan])
    assert observation_classes(tracked, cn0, 3, 40.0).tolist() == [0, 1, 2, 2, 2]  # unknown C/N0: strong
    assert observation_classes(tracked, cn0, 3, 30.0).tolist() == [0, 2, 2, 2, 2]
    assert observation_classes(tracked, cn0, 2, 40.0).tolist() == [0, 1, 1, 1, 1]
    with pytest.raises(InputError):
        observation_classes(tracked, cn0, 4, 40.0)


def test_user_matrix_and_validation() -> None:
    m = scheme_matrix([[2, 0], [0, 3]])
    assert m.tolist() == [[2, 2, 0], [0, 0, 3]]
    assert scheme_matrix([[1, 0, 0], [0, 1, 0], [0, 0, 1]]).shape == (3, 3)
    for bad in ([[1, 2, 3, 4], [1, 2, 3, 4]], [[1, 2]], [[1, float("nan")], [0, 1]]):
        with pytest.raises(InputError):
            scheme_matrix(bad)
    with pytest.raises(ValueError, match="valid: ss22, ss23, ss32, ss33, prob, gn"):
        MatchConfig(scheme="ss99")
    assert MatchConfig(scheme="SS33").scoring.scheme == "ss33"
    own = MatchConfig(scheme="ss33", score_matrix=[[2, 0], [0, 3]])
    assert own.scoring.scorer.name == "custom" and own.scoring.scheme_label == "custom"
    with pytest.raises(ValueError, match="discrete schemes"):
        MatchConfig(scheme="prob", score_matrix=[[2, 0], [0, 3]])


@pytest.mark.parametrize("name", list(PAPER_TABLES))
def test_score_from_masks_equals_explicit_sum(name: str) -> None:
    rng = np.random.default_rng(7)
    n_sat, n_cand = 23, 41
    a_red = rng.random((n_sat, n_cand)) < 0.6
    a_full = a_red & (rng.random((n_sat, n_cand)) < 0.7)
    code = a_red.astype(int) + a_full
    tracked = rng.random(n_sat) < 0.6
    cn0 = np.where(tracked, rng.uniform(20, 50, n_sat), np.nan)
    s = SCHEMES[name]
    assert isinstance(s, DiscreteScheme)
    m = s.array()
    oc = observation_classes(tracked, cn0, m.shape[0], 40.0)
    table = table_from_matrix(m, oc)
    got = score_from_masks(table, a_red, a_full)
    want = np.array([sum(m[oc[s], code[s, c]] for s in range(n_sat)) for c in range(n_cand)])
    assert np.allclose(got, want, atol=1e-4)


def test_prob_table_formula_and_untracked() -> None:
    model = CN0Model(coefficients=[-1.0, 0.04], p_floor=0.01)
    cn0 = np.array([45.0, 30.0, np.nan])
    tracked = np.array([True, True, False])
    t, use = prob_table(cn0, tracked, model, p_max=0.9, p_min=0.2)
    assert use.tolist() == [True, True, False] and np.all(t[2] == 0.0)
    p = model.p_los(np.array([45.0]))[0]
    assert p == pytest.approx(0.8)
    assert t[0, 2] == pytest.approx(np.log(0.9 * p + 0.1 * (1 - p)))
    assert t[0, 0] == pytest.approx(np.log(0.2 * p + 0.8 * (1 - p)))
    assert t[0, 1] == t[0, 0]  # diffracted counts as blocked unless p_diffracted is given
    t2, use2 = prob_table(cn0, tracked, model, p_max=0.9, p_min=0.2, p_diffracted=0.5, p_untracked=0.1)
    assert use2.all()
    assert t2[0, 1] == pytest.approx(np.log(0.5))
    assert t2[2, 2] == pytest.approx(np.log(0.9 * 0.1 + 0.1 * 0.9))
    assert t2[2, 0] > t2[2, 2]  # an untracked satellite favours candidates where it is blocked
    with pytest.raises(InputError):
        prob_table(cn0, tracked, model, p_max=0.2, p_min=0.5)


def test_fit_recovers_a_known_curve() -> None:
    rng = np.random.default_rng(0)
    c = rng.uniform(20, 50, 20000)
    p_true = np.clip(-0.5 + 0.025 * c, 0, 1)
    los = rng.random(len(c)) < p_true
    m = fit_cn0_model(c, los, degree=2, dataset="synthetic")
    assert m.p_los(np.array([30.0, 40.0]))[0] == pytest.approx(0.25, abs=0.03)
    assert m.p_los(np.array([40.0]))[0] == pytest.approx(0.5, abs=0.03)
    assert m.provenance["n_samples"] == 20000 and m.provenance["dataset"] == "synthetic"
    assert 38 < m.threshold_dbhz() < 42
    with pytest.raises(InputError):
        fit_cn0_model(c[:3], los[:3])
    with pytest.raises(InputError):
        fit_cn0_model(c, np.ones(len(c), dtype=bool))


def test_shipped_model_has_provenance_and_is_increasing() -> None:
    m = default_cn0_model()
    pv = m.provenance
    for key in ("dataset", "n_samples", "method", "fit_date", "source_file"):
        assert key in pv
    assert pv["n_samples"] == 542
    p = m.p_los(np.arange(25.0, 51.0))
    assert np.all(np.diff(p) >= -1e-12) and p[-1] > 0.8 and p[0] < 0.2
