"""One bounding-box parser for the CLI, the server and the client: the same verdict on the same input."""

from __future__ import annotations

import math

import pytest

from shadowmatch.core.bbox import check_bbox, format_bbox, parse_bbox
from shadowmatch.core.errors import InputError


def test_a_box_parses_and_round_trips() -> None:
    b = parse_bbox("114.1,22.2,114.2,22.3")
    assert b == (114.1, 22.2, 114.2, 22.3)
    assert parse_bbox(format_bbox(b)) == b
    assert parse_bbox(" 114.1, 22.2 ,114.2,22.3 ") == b  # float() takes the spaces
    assert check_bbox([1, 2, 1, 2]) == (1.0, 2.0, 1.0, 2.0)  # a point is a box
    assert check_bbox((-180, -90, 180, 90)) == (-180.0, -90.0, 180.0, 90.0)


@pytest.mark.parametrize("text, needle", [
    ("1,2,3", "got 3 values"),
    ("1,2,3,4,5", "got 5 values"),
    ("a,2,3,4", "four comma-separated numbers"),
    ("", "got 1 values"),
    ("nan,2,3,4", "NaN and infinity"),
    ("1,2,inf,4", "NaN and infinity"),
    ("10,20,5,30", "antimeridian"),
    ("1,30,2,20", "min_lat 30.0 > max_lat 20.0"),
    ("-181,0,0,1", "longitudes in [-180, 180]"),
    ("0,-91,1,0", "latitudes in [-90, 90]"),
])
def test_bad_boxes_say_what_is_wrong(text: str, needle: str) -> None:
    with pytest.raises(InputError, match=None) as exc:
        parse_bbox(text)
    assert needle in str(exc.value)


@pytest.mark.parametrize("values", [(1, 2, 3), "1,2,3,4", (1, 2, "x", 4), (1, 2, math.nan, 4), None])
def test_check_refuses_what_is_not_four_finite_numbers(values: object) -> None:
    with pytest.raises(InputError, match="bbox"):
        check_bbox(values)  # type: ignore[arg-type]


def test_a_long_text_is_shortened_in_the_message() -> None:
    with pytest.raises(InputError) as exc:
        parse_bbox("x" * 500)
    assert len(str(exc.value)) < 200
