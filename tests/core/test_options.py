"""MatchConfig's option groups and their flat names: the same configuration nested or flat, every field with
one flat name, copies validated."""

from __future__ import annotations

import pydantic
import pytest

from shadowmatch.core.match.options import _GROUPS, FLAT_NAMES, FilterOptions, MatchConfig, SearchOptions


def test_every_field_of_every_group_has_exactly_one_flat_name() -> None:
    fields = [(g, f) for g, model in _GROUPS.items() for f in model.model_fields]
    assert sorted(FLAT_NAMES.values()) == sorted(fields)  # a collision would have dropped one
    assert len(set(FLAT_NAMES.values())) == len(FLAT_NAMES)


def test_flat_and_nested_are_the_same_configuration() -> None:
    flat = MatchConfig(radius_m=20, search="street", filter="grid", filter_outlier_prob=0.02, calibrate="off",
                       prior="initial", prior_along_sigma_m=7.0, ranging="off", sigma_floor_m=2.0)
    nested = MatchConfig.model_validate({
        "search": {"radius_m": 20, "shape": "street"}, "filter": {"kind": "grid", "outlier_prob": 0.02},
        "calibration": {"mode": "off"}, "prior": {"mode": "initial", "along_sigma_m": 7.0},
        "ranging": {"mode": "off"}, "uncertainty": {"sigma_floor_m": 2.0}})
    assert flat == nested
    assert flat.search.shape == "street" and flat.filter.kind == "grid" and flat.calibration.mode == "off"
    mixed = MatchConfig(search=SearchOptions(radius_m=20, shape="street"), filter="grid", filter_outlier_prob=0.02,
                        calibrate="off", prior="initial", prior_along_sigma_m=7.0, ranging="off", sigma_floor_m=2.0)
    assert mixed == flat
    # through JSON both ways
    assert MatchConfig.model_validate_json(flat.model_dump_json()) == flat
    assert flat.flat()["filter"] == "grid" and flat.flat()["search_sigma_k"] == 3.0


def test_a_name_given_flat_and_in_its_group_is_an_error() -> None:
    with pytest.raises(pydantic.ValidationError, match="radius_m given both flat and in the group"):
        MatchConfig.model_validate({"radius_m": 20, "search": {"radius_m": 25}})
    with pytest.raises(pydantic.ValidationError, match="Extra inputs"):
        MatchConfig(radius=20)


def test_errors_name_the_group_and_field() -> None:
    with pytest.raises(pydantic.ValidationError) as exc:
        MatchConfig(p_min=0.9)
    assert exc.value.errors()[0]["loc"] == ("scoring", "p_min")


def test_updated_applies_flat_names_and_validates() -> None:
    base = MatchConfig(max_tiles=10, motion="drive")
    cfg = base.updated(filter="none", prior="none", height_offset_m=3.0)
    assert (cfg.filter.kind, cfg.prior.mode, cfg.calibration.height_offset_m) == ("none", "none", 3.0)
    assert cfg.filter.motion == "drive" and cfg.search.max_tiles == 10  # the rest kept
    assert "max_tiles" in cfg.search.model_fields_set and "motion" in cfg.filter.model_fields_set
    assert base.filter.kind == "smoother"  # the original untouched
    with pytest.raises(pydantic.ValidationError):
        base.updated(radius_m=-1.0)
    with pytest.raises(ValueError, match="unknown option"):
        base.updated(nope=1)
    assert base.updated(filter=FilterOptions(kind="grid")).filter.kind == "grid"


def test_antenna_height_follows_the_motion_unless_given() -> None:
    assert MatchConfig(motion="drive").antenna_height_m() == 1.8
    assert MatchConfig(motion="walk").antenna_height_m() is None
    assert MatchConfig(motion="drive", antenna_height_m=1.2).antenna_height_m() == 1.2
