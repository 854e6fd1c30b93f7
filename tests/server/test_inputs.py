"""The request-input layer (``shadowmatch.server.inputs``): whatever is wrong with a body, query or date is
a 4xx with the project's error body, the same on ``/v1/match`` and ``/v1/match/batch``, logged once at most.

Regression tests of the reliability issue, item 1 (each failed before the fix with a 500, or a 400 from
FastAPI's own body parser, or a NaN let through)."""

from __future__ import annotations

import json
import logging
from typing import Any

import pytest

from shadowmatch.server.app import create_app
from shadowmatch.server.settings import Settings

from .test_app import call, epoch_json, nmea_log


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from .conftest import make_test_archive

    path = make_test_archive(tmp_path_factory.mktemp("inputs") / "fine.pmtiles", points_per_side=32, n_az=72,
                             seed=3, build_id="fine-0001")
    return create_app(Settings(archives=[f"fine={path}"], access_log=False))


def post(app: Any, path: str, text: str, ctype: str = "application/json") -> Any:
    return call(app, "POST", path, content=text.encode(), headers={"content-type": ctype})


def match_and_batch(app: Any, epoch_text: str, config_text: str = "null") -> list[Any]:
    """The same epoch (and config) as a /v1/match body and as a one-epoch /v1/match/batch body."""
    return [post(app, "/v1/match", f'{{"epoch": {epoch_text}, "config": {config_text}}}'),
            post(app, "/v1/match/batch", f'{{"epochs": [{epoch_text}], "config": {config_text}}}')]


def fields(r: Any) -> dict[str, str]:
    body = r.json()
    assert set(body) >= {"error", "message", "request_id"}, body
    return {d["field"]: d["message"] for d in body.get("errors") or []}


@pytest.mark.parametrize("utc", ["0001-01-01T00:00:00+01:00", "9999-12-31T23:30:00-01:00"])
def test_epoch_time_outside_utc_years_is_422_on_both_routes(app: Any, utc: str, caplog: Any) -> None:
    with caplog.at_level(logging.ERROR, logger="shadowmatch.server"):
        single, batch = match_and_batch(app, json.dumps(epoch_json(utc=utc)))
    assert single.status_code == batch.status_code == 422, (single.text, batch.text)
    assert "years 1 to 9999" in fields(single)["epoch.utc"]
    assert "years 1 to 9999" in fields(batch)["epochs[0].utc"]
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


@pytest.mark.parametrize("key", ["start_utc", "end_utc"])
def test_batch_window_outside_utc_years_is_422(app: Any, key: str) -> None:
    body = {"epochs": [epoch_json()], key: "0001-01-01T00:00:00+01:00"}
    r = post(app, "/v1/match/batch", json.dumps(body))
    assert r.status_code == 422 and key in fields(r), r.text
    r = call(app, "POST", f"/v1/match/batch?{key}=0001-01-01T00:00:00%2B01:00", content=nmea_log(2),
             headers={"content-type": "text/plain"})
    assert r.status_code == 422 and f"query.{key}" in fields(r), r.text


@pytest.mark.parametrize("text, needle", [
    ("[" * 3000, "nests deeper than 64"),
    ("{\"epoch\": " * 100 + "1" + "}" * 100, "nests deeper than 64"),
    ("1" * 5000, "at most 400 digits"),
    ('{"epoch": {"utc": "2021-05-19T02:30:00Z", "satellites": [], "velocity_sigma_mps": 1' + "0" * 5000 + "}}",
     "at most 400 digits"),
    ("{not json", "not valid JSON"),
    ("\udcff", "not"),
])
def test_unreadable_bodies_answer_alike_on_both_routes(app: Any, text: str, needle: str, caplog: Any) -> None:
    raw = text.encode("utf-8", "surrogateescape")
    with caplog.at_level(logging.ERROR, logger="shadowmatch.server"):
        rs = [call(app, "POST", p, content=raw, headers={"content-type": "application/json"})
              for p in ("/v1/match", "/v1/match/batch")]
    for r in rs:
        assert r.status_code == 422 and r.json()["error"] == "validation_error", r.text
        assert any(needle in m for m in fields(r).values()), r.text
    assert rs[0].json()["message"] == rs[1].json()["message"]
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e400"])
@pytest.mark.parametrize("config, field", [
    ('{{"cn0_model": {{"coefficients": [{v}, 0.1]}}}}', "config.cn0_model.coefficients[0]"),
    ('{{"cn0_model": {{"coefficients": [0.1], "cn0_range_dbhz": [{v}, 50]}}}}', "config.cn0_model.cn0_range_dbhz[0]"),
    ('{{"cn0_model": {{"coefficients": [0.1], "provenance": {{"fit": {v}}}}}}}', "config.cn0_model.provenance.fit"),
    ('{{"filter": "particle", "filter_reset_gap_s": {v}}}', "config.filter_reset_gap_s"),
])
def test_non_finite_numbers_anywhere_are_422(app: Any, literal: str, config: str, field: str) -> None:
    """docs/api.md: NaN and Infinity are rejected wherever a number is expected, also in fields of any type."""
    for r in match_and_batch(app, json.dumps(epoch_json()), config.format(v=literal)):
        assert r.status_code == 422, r.text
        assert "finite" in fields(r)[field]


@pytest.mark.parametrize("config, field, needle", [
    ({"scheme": "ss33", "score_matrix": [[1e308, -1e308, 1e308], [-1e308, 1e308, -1e308], [1e308, 1e308, -1e308]]},
     "config.scoring", "±1e+06"),
    ({"cn0_model": {"coefficients": [1e308, -1e308, 1e308]}}, "config.scoring.cn0_model.coefficients", "±1e+06"),
    ({"cn0_model": {"form": "logistic", "coefficients": [1e308, -1e308]}}, "config.scoring.cn0_model.coefficients", "±1e+06"),
    ({"cn0_model": {"coefficients": [0.1], "cn0_range_dbhz": [60, 20]}}, "config.scoring.cn0_model.cn0_range_dbhz", "low ≤ high"),
    ({"filter": "particle", "seed": -5}, "config.filter.seed", "≥ 0"),
    ({"filter": "particle", "seed": 2**64}, "config.filter.seed", "≤"),
])
def test_values_that_overflow_matching_are_refused(app: Any, config: dict[str, Any], field: str, needle: str) -> None:
    """Finite but huge scores summed to ±inf and matching failed with "argmin of an empty sequence"."""
    for r in match_and_batch(app, json.dumps(epoch_json()), json.dumps(config)):
        assert r.status_code == 422, r.text
        assert needle in fields(r)[field], r.text


def test_query_config_goes_through_the_same_door(app: Any) -> None:
    for q, field in [("%7B%22radius_m%22%3A%20NaN%7D", "query.config.radius_m"), ("%5B" * 200, "query.config"),
                     ("%7Bnope", "query.config")]:
        r = call(app, "POST", f"/v1/match/batch?config={q}", content=nmea_log(2), headers={"content-type": "text/plain"})
        assert r.status_code == 422 and field in fields(r), r.text


def test_match_refuses_other_media_types(app: Any) -> None:
    r = post(app, "/v1/match", json.dumps({"epoch": epoch_json()}), ctype="text/plain")
    assert r.status_code == 415 and r.json()["error"] == "unsupported_media_type"
    assert post(app, "/v1/match", json.dumps({"epoch": epoch_json()}), ctype="application/json; charset=utf-8"
                ).status_code == 200


def test_a_validator_that_lets_anything_escape_is_still_the_inputs_fault(caplog: Any) -> None:
    """The class of fault: any exception raised while validating a body is a 422, never a 500."""
    from pydantic import BaseModel, field_validator

    from shadowmatch.server.errors import FieldError
    from shadowmatch.server.inputs import read_model

    class Fragile(BaseModel):
        n: int

        @field_validator("n")
        @classmethod
        def _boom(cls, v: int) -> int:
            return 1 // (v - v)  # ZeroDivisionError, not a ValueError

    with caplog.at_level(logging.WARNING, logger="shadowmatch.server"), pytest.raises(FieldError) as ei:
        read_model(Fragile, b'{"n": 3}')
    assert ei.value.detail[0]["field"] == "body" and "ZeroDivisionError" in ei.value.detail[0]["message"]
    assert any("a validator should raise ValueError" in r.getMessage() for r in caplog.records)


def test_a_real_500_is_logged_once(app: Any, caplog: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """A bug still answers 500 internal_error, and its traceback is logged once, not twice."""
    from shadowmatch.core.match import matching

    def broken(*a: Any, **k: Any) -> Any:
        raise RuntimeError("a bug")

    monkeypatch.setattr(matching, "match_epoch", broken)
    with caplog.at_level(logging.ERROR, logger="shadowmatch.server"):
        r = post(app, "/v1/match", json.dumps({"epoch": epoch_json()}))
    assert r.status_code == 500 and r.json()["error"] == "internal_error"
    assert len([x for x in caplog.records if x.levelno >= logging.ERROR]) == 1


def test_openapi_nmea_example_is_read_by_the_server(app: Any) -> None:
    """Item 9: the text/plain example of /v1/match/batch had a wrong checksum (*47 for *54)."""
    from shadowmatch.core.obs.nmea import parse_nmea_lines
    from shadowmatch.core.obs.observations import ReadStats

    spec = call(app, "GET", "/openapi.json").json()
    example = spec["paths"]["/v1/match/batch"]["post"]["requestBody"]["content"]["text/plain"]["example"]
    stats = ReadStats()
    assert len(parse_nmea_lines(example.splitlines(), stats=stats)) == 1 and not stats.skipped
    r = call(app, "POST", "/v1/match/batch", content=example, headers={"content-type": "text/plain"})
    assert r.status_code == 200 and r.json()["n_epochs"] == 1, r.text
    body = spec["paths"]["/v1/match"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert body == {"$ref": "#/components/schemas/MatchRequest"} and "MatchRequest" in spec["components"]["schemas"]

