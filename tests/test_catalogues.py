"""Tests of tolalloc.catalogues: ISO 286-1 standard tolerances and ISO 492 bearing classes.

Reference values are typed here from the standards' tables, independently of the packaged CSV
files: ISO 286-1:2010 Table 1 (standard tolerance grades, µm) and NSK Rolling Bearings
CAT.No.E1102e Tables 8.2.1 (inner rings) and 8.2.2 (outer rings), after ISO 492.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
from importlib.resources import files

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tolalloc.catalogues import (
    BEARING_CLASS_ALIASES,
    BEARING_CLASSES,
    ISO286_GRADES,
    BearingRingTolerance,
    Iso286Row,
    bearing_class,
    iso286_grade,
    iso286_row,
    iso286_table,
    iso286_tolerance,
    iso492_inner_ring,
    iso492_outer_ring,
    iso492_table,
)
from tolalloc.errors import CatalogueError, ProblemError

# ---------------------------------------------------------------------------------------------
# ISO 286-1:2010 Table 1, typed row by row from the standard: (over, up to and including) [mm]
# -> IT1 … IT18 [µm]; IT01 and IT0 (defined up to 500 mm only) in a separate dict below.
# ---------------------------------------------------------------------------------------------
ISO286_TABLE_1 = {
    (0, 3): (0.8, 1.2, 2, 3, 4, 6, 10, 14, 25, 40, 60, 100, 140, 250, 400, 600, 1000, 1400),
    (3, 6): (1, 1.5, 2.5, 4, 5, 8, 12, 18, 30, 48, 75, 120, 180, 300, 480, 750, 1200, 1800),
    (6, 10): (1, 1.5, 2.5, 4, 6, 9, 15, 22, 36, 58, 90, 150, 220, 360, 580, 900, 1500, 2200),
    (10, 18): (1.2, 2, 3, 5, 8, 11, 18, 27, 43, 70, 110, 180, 270, 430, 700, 1100, 1800, 2700),
    (18, 30): (1.5, 2.5, 4, 6, 9, 13, 21, 33, 52, 84, 130, 210, 330, 520, 840, 1300, 2100, 3300),
    (30, 50): (1.5, 2.5, 4, 7, 11, 16, 25, 39, 62, 100, 160, 250, 390, 620, 1000, 1600, 2500, 3900),
    (50, 80): (2, 3, 5, 8, 13, 19, 30, 46, 74, 120, 190, 300, 460, 740, 1200, 1900, 3000, 4600),
    (80, 120): (2.5, 4, 6, 10, 15, 22, 35, 54, 87, 140, 220, 350, 540, 870, 1400, 2200, 3500, 5400),
    (120, 180): (3.5, 5, 8, 12, 18, 25, 40, 63, 100, 160, 250, 400, 630, 1000, 1600, 2500, 4000,
                 6300),
    (180, 250): (4.5, 7, 10, 14, 20, 29, 46, 72, 115, 185, 290, 460, 720, 1150, 1850, 2900, 4600,
                 7200),
    (250, 315): (6, 8, 12, 16, 23, 32, 52, 81, 130, 210, 320, 520, 810, 1300, 2100, 3200, 5200,
                 8100),
    (315, 400): (7, 9, 13, 18, 25, 36, 57, 89, 140, 230, 360, 570, 890, 1400, 2300, 3600, 5700,
                 8900),
    (400, 500): (8, 10, 15, 20, 27, 40, 63, 97, 155, 250, 400, 630, 970, 1550, 2500, 4000, 6300,
                 9700),
    (500, 630): (9, 11, 16, 22, 32, 44, 70, 110, 175, 280, 440, 700, 1100, 1750, 2800, 4400, 7000,
                 11000),
    (630, 800): (10, 13, 18, 25, 36, 50, 80, 125, 200, 320, 500, 800, 1250, 2000, 3200, 5000,
                 8000, 12500),
    (800, 1000): (11, 15, 21, 28, 40, 56, 90, 140, 230, 360, 560, 900, 1400, 2300, 3600, 5600,
                  9000, 14000),
    (1000, 1250): (13, 18, 24, 33, 47, 66, 105, 165, 260, 420, 660, 1050, 1650, 2600, 4200, 6600,
                   10500, 16500),
    (1250, 1600): (15, 21, 29, 39, 55, 78, 125, 195, 310, 500, 780, 1250, 1950, 3100, 5000, 7800,
                   12500, 19500),
    (1600, 2000): (18, 25, 35, 46, 65, 92, 150, 230, 370, 600, 920, 1500, 2300, 3700, 6000, 9200,
                   15000, 23000),
    (2000, 2500): (22, 30, 41, 55, 78, 110, 175, 280, 440, 700, 1100, 1750, 2800, 4400, 7000,
                   11000, 17500, 28000),
    (2500, 3150): (26, 36, 50, 68, 96, 135, 210, 330, 540, 860, 1350, 2100, 3300, 5400, 8600,
                   13500, 21000, 33000),
}  # fmt: skip
# ISO 286-1 IT01 and IT0 [µm], sizes up to 500 mm.
ISO286_FINE = {
    (0, 3): (0.3, 0.5), (3, 6): (0.4, 0.6), (6, 10): (0.4, 0.6), (10, 18): (0.5, 0.8),
    (18, 30): (0.6, 1), (30, 50): (0.6, 1), (50, 80): (0.8, 1.2), (80, 120): (1, 1.5),
    (120, 180): (1.2, 2), (180, 250): (2, 3), (250, 315): (2.5, 4), (315, 400): (3, 5),
    (400, 500): (4, 6),
}  # fmt: skip

COARSE_GRADES = ISO286_GRADES[2:]


def _packaged_rows(name: str) -> list[dict[str, str]]:
    text = (files("tolalloc") / "data" / name).read_text(encoding="utf-8")
    return list(csv.DictReader(io.StringIO(text)))


def test_grade_names() -> None:
    """ISO 286-1 clause 5: 20 grades IT01, IT0, IT1 … IT18, from the finest."""
    assert ISO286_GRADES == ("IT01", "IT0", *(f"IT{n}" for n in range(1, 19)))
    assert len(ISO286_GRADES) == 20


@pytest.mark.parametrize(
    ("grade", "size", "expected"),
    [
        # Spot values named in the brief and the data README (ISO 286-1 Table 1).
        ("IT6", 200, 29),  # 180–250, the paper's la = lb = 200 mm
        ("IT6", 100, 22),  # 80–120, the paper's lc = 100 mm
        ("IT6", 60, 19),  # 50–80, the paper's lz2 = ly2 = 60 mm
        ("IT18", 3000, 33000),  # 2500–3150
        ("IT01", 450, 4),  # 400–500
        ("IT0", 450, 6),  # 400–500
        ("IT7", 25, 21),  # 18–30
        ("IT1", 2, 0.8),  # 0–3
        ("IT3", 1500, 29),  # 1250–1600
        ("IT11", 700, 500),  # 630–800
        ("IT12", 15, 180),  # 10–18
        ("IT9", 40, 62),  # 30–50
        ("IT5", 7, 6),  # 6–10
        ("IT14", 5, 300),  # 3–6
        ("IT2", 2200, 30),  # 2000–2500
        ("IT16", 1100, 6600),  # 1000–1250
        ("IT8", 350, 89),  # 315–400
        ("IT4", 300, 16),  # 250–315
        ("IT10", 150, 160),  # 120–180
        ("IT13", 900, 1400),  # 800–1000
        ("IT15", 1800, 6000),  # 1600–2000
        ("IT17", 550, 7000),  # 500–630
        ("IT1", 0.001, 0.8),  # smallest sizes: the first row is "up to 3"
    ],
)
def test_iso286_spot_values(grade: str, size: float, expected: float) -> None:
    """Spot values of ISO 286-1:2010 Table 1 (row given in each case's comment)."""
    assert iso286_tolerance(grade, size) == expected


@pytest.mark.parametrize(("bounds", "values"), list(ISO286_TABLE_1.items()))
def test_iso286_every_row_matches_the_standard(
    bounds: tuple[float, float], values: tuple[float, ...]
) -> None:
    """Every IT1–IT18 cell of ISO 286-1 Table 1 (typed above), at the row's middle and ends."""
    over, up_to = bounds
    for size in ((over + up_to) / 2, up_to, math.nextafter(over, math.inf)):
        for grade, value in zip(COARSE_GRADES, values, strict=True):
            assert iso286_tolerance(grade, size) == value, (grade, size)


@pytest.mark.parametrize(("bounds", "values"), list(ISO286_FINE.items()))
def test_iso286_fine_grades(bounds: tuple[float, float], values: tuple[float, float]) -> None:
    """IT01 and IT0 of ISO 286-1, rows up to 500 mm (typed above)."""
    over, up_to = bounds
    for size in ((over + up_to) / 2, up_to):
        assert iso286_tolerance("IT01", size) == values[0]
        assert iso286_tolerance("IT0", size) == values[1]


def test_iso286_boundaries_of_every_packaged_row() -> None:
    """Ranges are "over A up to and including B" (ISO 286-1 Table 1): B and B - 1e-9 belong to
    the row ending at B, B + 1e-9 to the next row; checked for every row and grade of the CSV."""
    rows = _packaged_rows("iso286_it_grades.csv")
    assert len(rows) == len(ISO286_TABLE_1) == 21
    checked = 0
    for index, row in enumerate(rows):
        up_to = float(row["up_to_mm"])
        following = rows[index + 1] if index + 1 < len(rows) else None
        for grade in ISO286_GRADES:
            if not row[grade]:
                continue
            value = float(row[grade])
            assert iso286_tolerance(grade, up_to) == value
            assert iso286_tolerance(grade, up_to - 1e-9) == value
            if following is not None and following[grade]:
                next_value = float(following[grade])
                assert iso286_tolerance(grade, up_to + 1e-9) == next_value
                assert iso286_tolerance(grade, math.nextafter(up_to, math.inf)) == next_value
            checked += 1
    assert checked == 13 * 20 + 8 * 18  # IT01/IT0 are empty above 500 mm


@pytest.mark.parametrize(
    ("size", "bounds"),
    [(3, (0, 3)), (3.000001, (3, 6)), (50, (30, 50)), (50.0000001, (50, 80)), (500, (400, 500)),
     (500.5, (500, 630)), (3150, (2500, 3150)), (1e-6, (0, 3))],
)  # fmt: skip
def test_iso286_row(size: float, bounds: tuple[float, float]) -> None:
    """Row selection "over A up to and including B" (ISO 286-1 Table 1)."""
    row = iso286_row(size)
    assert isinstance(row, Iso286Row)
    assert (row.over, row.up_to) == bounds
    assert list(row.grades) == list(ISO286_GRADES)
    expected = ISO286_TABLE_1[bounds]
    assert tuple(row.grades[grade] for grade in COARSE_GRADES) == expected
    fine = ISO286_FINE.get(bounds, (None, None))
    assert (row.grades["IT01"], row.grades["IT0"]) == fine


def test_iso286_row_is_a_fresh_copy() -> None:
    """Mutating a returned row must not corrupt the cached table (ISO 286-1 180–250 IT6 = 29)."""
    row = iso286_row(200)
    row.grades["IT6"] = -1.0
    assert iso286_row(200).grades["IT6"] == 29
    assert iso286_tolerance("IT6", 200) == 29


def test_iso286_table_json_shape() -> None:
    """`catalogue iso286 --json` for size 200, values of ISO 286-1 Table 1 row 180–250."""
    table = iso286_table(200)
    assert table == {
        "catalogue": "iso286",
        "size": 200,
        "range": [180, 250],
        "unit": "um",
        "grades": {
            "IT01": 2, "IT0": 3, "IT1": 4.5, "IT2": 7, "IT3": 10, "IT4": 14, "IT5": 20,
            "IT6": 29, "IT7": 46, "IT8": 72, "IT9": 115, "IT10": 185, "IT11": 290, "IT12": 460,
            "IT13": 720, "IT14": 1150, "IT15": 1850, "IT16": 2900, "IT17": 4600, "IT18": 7200,
        },
    }  # fmt: skip
    assert isinstance(table["grades"]["IT6"], int)  # reads like the table: 29, not 29.0
    assert type(table["size"]) is int
    assert json.dumps(table).count("29.0") == 0


def test_iso286_table_nulls_above_500() -> None:
    """ISO 286-1: IT01 and IT0 are not defined above 500 mm (JSON null); 500–630 IT6 = 44."""
    table = iso286_table(600.5)
    assert table["size"] == 600.5
    assert table["range"] == [500, 630]
    assert table["grades"]["IT01"] is None
    assert table["grades"]["IT0"] is None
    assert table["grades"]["IT6"] == 44
    assert '"IT01": null' in json.dumps(table)


@pytest.mark.parametrize(
    ("name", "canonical"),
    [("IT6", "IT6"), ("it6", "IT6"), ("It01", "IT01"), (" IT18 ", "IT18"), ("it0", "IT0")],
)
def test_iso286_grade_canonical(name: str, canonical: str) -> None:
    """Grade names of ISO 286-1 clause 5, case-insensitive."""
    assert iso286_grade(name) == canonical
    assert iso286_tolerance(name, 100) == iso286_tolerance(canonical, 100)


@pytest.mark.parametrize(
    ("grade", "suggestion"),
    [("IT19", None), ("IT 6", "IT6"), ("6", "IT6"), ("ITT6", "IT6"), ("h6", None), ("", None),
     ("IT-6", None), ("IT6.5", None)],
)  # fmt: skip
def test_iso286_unknown_grade(grade: str, suggestion: str | None) -> None:
    """ISO 286-1 defines only IT01, IT0, IT1 … IT18; the error suggests a close grade."""
    with pytest.raises(CatalogueError) as caught:
        iso286_tolerance(grade, 10)
    error = caught.value
    assert error.found == grade
    assert "IT01" in (error.expected or "")
    if suggestion is not None:
        assert error.suggestion == suggestion
    assert "unknown ISO 286 tolerance grade" in str(error)


def test_iso286_unknown_grade_it19_suggests_a_real_grade() -> None:
    """'IT19' is past ISO 286-1's coarsest grade IT18; any suggestion must be a real grade."""
    with pytest.raises(CatalogueError) as caught:
        iso286_grade("IT19")
    assert caught.value.suggestion in ISO286_GRADES


def test_iso286_grade_not_a_string() -> None:
    """A TOML integer 6 is not a grade name (ISO 286 grades are named IT6)."""
    with pytest.raises(CatalogueError) as caught:
        iso286_grade(6)  # type: ignore[arg-type]
    assert caught.value.suggestion == "IT6"


@pytest.mark.parametrize(
    "size", [0, 0.0, -1, -1e-9, 3150.0001, math.nextafter(3150, math.inf), 1e6]
)
def test_iso286_size_outside_the_table(size: float) -> None:
    """ISO 286-1 Table 1 covers nominal sizes over 0 up to and including 3150 mm."""
    with pytest.raises(CatalogueError, match="over 0 up to and including 3150 mm") as caught:
        iso286_tolerance("IT6", size)
    assert caught.value.found == size
    with pytest.raises(CatalogueError):
        iso286_row(size)
    with pytest.raises(CatalogueError):
        iso286_table(size)


@pytest.mark.parametrize("size", [True, "200", None, [200], math.nan, math.inf, -math.inf])
def test_iso286_size_not_a_number(size: object) -> None:
    """A nominal size is a finite number of millimetres (ISO 286-1 Table 1 is indexed by mm)."""
    with pytest.raises(CatalogueError, match="must be a"):
        iso286_tolerance("IT6", size)  # type: ignore[arg-type]


@pytest.mark.parametrize(("grade", "size"), [("IT0", 600), ("IT01", 500.001), ("it0", 3150)])
def test_iso286_fine_grades_undefined_above_500(grade: str, size: float) -> None:
    """ISO 286-1: IT01 and IT0 are not defined above 500 mm."""
    with pytest.raises(CatalogueError, match="not defined above 500 mm") as caught:
        iso286_tolerance(grade, size)
    assert caught.value.found == size
    assert isinstance(caught.value, ProblemError)  # the CLI reports it as an input error


def test_iso286_fine_grades_defined_at_500() -> None:
    """ISO 286-1 400–500 row: IT01 = 4 µm, IT0 = 6 µm, 500 mm included."""
    assert iso286_tolerance("IT01", 500) == 4
    assert iso286_tolerance("IT0", 500) == 6


@given(st.floats(min_value=1e-9, max_value=3150, allow_nan=False))
def test_iso286_grades_increase(size: float) -> None:
    """ISO 286-1 Table 1: at any size each grade is coarser than the previous one."""
    values = [iso286_tolerance(grade, size) for grade in COARSE_GRADES]
    assert all(finer < coarser for finer, coarser in itertools.pairwise(values))
    if size <= 500:
        assert iso286_tolerance("IT01", size) < iso286_tolerance("IT0", size) < values[0]


@given(st.floats(min_value=1e-9, max_value=3150, allow_nan=False))
def test_iso286_lookup_agrees_with_the_typed_table(size: float) -> None:
    """Random sizes against ISO 286-1 Table 1 typed above (row: A < size <= B)."""
    (bounds,) = [b for b in ISO286_TABLE_1 if b[0] < size <= b[1]]
    assert iso286_tolerance("IT7", size) == ISO286_TABLE_1[bounds][6]


# ---------------------------------------------------------------------------------------------
# ISO 492 (NSK CAT.No.E1102e Tables 8.2.1 and 8.2.2)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "canonical"),
    [
        ("normal", "normal"), ("Normal", "normal"), ("NORMAL", "normal"), ("0", "normal"),
        ("P0", "normal"), ("p0", "normal"), ("ABEC1", "normal"), ("ABEC 1", "normal"),
        ("abec-1", "normal"), ("G", "normal"), ("g", "normal"), (0, "normal"),
        ("6", "6"), ("P6", "6"), ("ABEC3", "6"), ("ABEC 3", "6"), ("E", "6"), (6, "6"),
        ("5", "5"), ("P5", "5"), ("ABEC5", "5"), ("D", "5"), (5, "5"), (" p 5 ", "5"),
        ("4", "4"), ("P4", "4"), ("ABEC7", "4"), ("abec 7", "4"), ("C", "4"), ("c", "4"),
        (4, "4"),
        ("2", "2"), ("P2", "2"), ("ABEC9", "2"), ("B", "2"), (2, "2"),
    ],
)  # fmt: skip
def test_bearing_class_aliases(name: str | int, canonical: str) -> None:
    """Equivalent class names per the data README: ISO 492 Normal/6/5/4/2 = P0/P6/P5/P4/P2 =
    ABEC 1/3/5/7/9 = old GB letters G/E/D/C/B = JIS 0/6/5/4/2 (the paper's "class C" = 4)."""
    assert bearing_class(name) == canonical


def test_bearing_classes_order() -> None:
    """ISO 492 classes from the coarsest (Normal) to the finest (2)."""
    assert BEARING_CLASSES == ("normal", "6", "5", "4", "2")
    for name in BEARING_CLASSES:
        assert bearing_class(name) == name


def test_bearing_aliases_agree_with_the_packaged_csv() -> None:
    """Each CSV row's ABEC / DIN-GB code / old GB letter / JIS columns name the row's class."""
    for row in _packaged_rows("bearing_classes.csv"):
        canonical = bearing_class(row["iso492_class"])
        for column in ("abma_abec", "din_gbt307_code", "old_gb_letter", "jis_b1514_class"):
            assert bearing_class(row[column]) == canonical, (row[column], canonical)
        assert "".join(row["abma_abec"].split()) in BEARING_CLASS_ALIASES[canonical]
        assert row["din_gbt307_code"] in BEARING_CLASS_ALIASES[canonical]
        assert row["old_gb_letter"] in BEARING_CLASS_ALIASES[canonical]


@pytest.mark.parametrize(
    ("name", "suggestion"),
    [("ABEC8", None), ("P7", None), ("P44", "P4"), ("nromal", "normal"), ("class 4", None),
     ("X", None), ("", None), (3, None), (True, None), (4.0, None)],
)  # fmt: skip
def test_bearing_class_unknown(name: object, suggestion: str | None) -> None:
    """ISO 492 has no such class (ABEC 8, P7, class 3 do not exist); suggestion when close."""
    with pytest.raises(CatalogueError) as caught:
        bearing_class(name)  # type: ignore[arg-type]
    assert caught.value.found == name
    if suggestion is not None:
        assert caught.value.suggestion == suggestion


# NSK CAT.No.E1102e Table 8.2.1, inner rings: bore range -> {class: (Δdmp lower, Kia)} [µm];
# every upper deviation is 0.
NSK_INNER = {
    (10, 18): {"normal": (-8, 10), "6": (-7, 7), "5": (-5, 4), "4": (-4, 2.5), "2": (-2.5, 1.5)},
    (18, 30): {"normal": (-10, 13), "6": (-8, 8), "5": (-6, 4), "4": (-5, 3), "2": (-2.5, 2.5)},
    (30, 50): {"normal": (-12, 15), "6": (-10, 10), "5": (-8, 5), "4": (-6, 4), "2": (-2.5, 2.5)},
    (50, 80): {"normal": (-15, 20), "6": (-12, 10), "5": (-9, 5), "4": (-7, 4), "2": (-4, 2.5)},
    (80, 120): {"normal": (-20, 25), "6": (-15, 13), "5": (-10, 6), "4": (-8, 5), "2": (-5, 2.5)},
    (180, 250): {"normal": (-30, 40), "6": (-22, 20), "5": (-15, 10), "4": (-12, 8),
                 "2": (-8, 5)},
    (400, 500): {"normal": (-45, 65), "6": (-35, 35)},
}  # fmt: skip


@pytest.mark.parametrize(("bounds", "classes"), list(NSK_INNER.items()))
def test_iso492_inner_ring_spot_values(
    bounds: tuple[float, float], classes: dict[str, tuple[float, float]]
) -> None:
    """NSK Table 8.2.1 (ISO 492 inner rings), at the middle and both ends of the bore range."""
    over, up_to = bounds
    for bore in ((over + up_to) / 2, up_to, over + 1e-9):
        for name, (lower, kia) in classes.items():
            ring = iso492_inner_ring(name, bore)
            assert isinstance(ring, BearingRingTolerance)
            assert ring.ring == "inner"
            assert ring.bearing_class == name
            assert (ring.over, ring.up_to) == bounds
            assert ring.mean_diameter_deviation_upper == 0
            assert ring.mean_diameter_deviation_lower == lower
            assert ring.radial_runout == kia
            assert ring.runout_symbol == "Kia"


def test_iso492_inner_ring_bore_15() -> None:
    """NSK Table 8.2.1, bore 10–18 mm: Kia Normal 10, 6 7, 5 4, 4 2.5, 2 1.5 µm; the paper's
    class C (= 4) bearing at 15 mm bore has Kia 2.5 µm."""
    kia = {name: iso492_inner_ring(name, 15).radial_runout for name in BEARING_CLASSES}
    assert kia == {"normal": 10, "6": 7, "5": 4, "4": 2.5, "2": 1.5}
    assert iso492_inner_ring("C", 15).radial_runout == 2.5
    assert iso492_inner_ring("ABEC 7", 15) == iso492_inner_ring(4, 15)


def test_iso492_inner_ring_boundaries() -> None:
    """NSK Table 8.2.1 ranges are "over … incl.": bore 30 is in 18–30 (Normal Kia 13), 30 + 1e-9
    in 30–50 (Kia 15); bore 18 is in 10–18 (Kia 10); 0.6 mm is included in the first group."""
    assert iso492_inner_ring("normal", 30).radial_runout == 13
    assert (iso492_inner_ring("normal", 30).over, iso492_inner_ring("normal", 30).up_to) == (18, 30)
    assert iso492_inner_ring("normal", 30 + 1e-9).radial_runout == 15
    assert iso492_inner_ring("normal", 18).radial_runout == 10
    assert iso492_inner_ring("normal", 18.000001).radial_runout == 13
    assert iso492_inner_ring("6", 0.6).radial_runout == 5  # first row 0.6–2.5: class 6 Kia 5
    assert iso492_inner_ring("6", 2.5).radial_runout == 5
    assert iso492_inner_ring("6", 2.5 + 1e-9).radial_runout == 6  # 2.5–10: Kia 6
    assert iso492_inner_ring("normal", 500).radial_runout == 65


def test_iso492_every_packaged_row_boundary() -> None:
    """For every row of the packaged ISO 492 table: the upper bound belongs to the row
    ("incl."), just above the lower bound too, and the lower bound itself only for the first
    row of its class (NSK footnote: 0.6 mm / 2.5 mm included in the first group)."""
    rows = _packaged_rows("bearing_classes.csv")
    lookup = {"inner": iso492_inner_ring, "outer": iso492_outer_ring}
    first_over: dict[tuple[str, str], float] = {}
    for row in rows:
        key = (row["ring"], row["iso492_class"])
        first_over[key] = min(first_over.get(key, math.inf), float(row["over_mm"]))
    for row in rows:
        function = lookup[row["ring"]]
        over, up_to = float(row["over_mm"]), float(row["incl_mm"])
        for size in (up_to, math.nextafter(over, math.inf)):
            ring = function(row["iso492_class"], size)
            assert ring.radial_runout == float(row["radial_runout_um"])
            assert ring.mean_diameter_deviation_lower == float(row["mean_dia_dev_lower_um"])
            assert ring.mean_diameter_deviation_upper == float(row["mean_dia_dev_upper_um"])
        if over == first_over[(row["ring"], row["iso492_class"])]:
            assert function(row["iso492_class"], over).up_to == up_to
        else:
            assert function(row["iso492_class"], over).up_to == over


# NSK CAT.No.E1102e Table 8.2.2, outer rings: outside-diameter range -> {class: (ΔDmp lower,
# Kea)} [µm]; every upper deviation is 0.
NSK_OUTER = {
    (6, 18): {"normal": (-8, 15), "6": (-7, 8), "5": (-5, 5), "4": (-4, 3), "2": (-2.5, 1.5)},
    (18, 30): {"normal": (-9, 15), "6": (-8, 9), "5": (-6, 6), "4": (-5, 4), "2": (-4, 2.5)},
    (30, 50): {"normal": (-11, 20), "6": (-9, 10), "5": (-7, 7), "4": (-6, 5), "2": (-4, 2.5)},
    (50, 80): {"normal": (-13, 25), "6": (-11, 13), "5": (-9, 8), "4": (-7, 5), "2": (-4, 4)},
    (80, 120): {"normal": (-15, 35), "6": (-13, 18), "5": (-10, 10), "4": (-8, 6), "2": (-5, 5)},
    (315, 400): {"normal": (-40, 70), "6": (-28, 35), "5": (-20, 20), "4": (-15, 13),
                 "2": (-10, 8)},
}  # fmt: skip


@pytest.mark.parametrize(("bounds", "classes"), list(NSK_OUTER.items()))
def test_iso492_outer_ring_spot_values(
    bounds: tuple[float, float], classes: dict[str, tuple[float, float]]
) -> None:
    """NSK Table 8.2.2 (ISO 492 outer rings), at the middle and upper end of the range."""
    over, up_to = bounds
    for diameter in ((over + up_to) / 2, up_to):
        for name, (lower, kea) in classes.items():
            ring = iso492_outer_ring(name, diameter)
            assert ring.ring == "outer"
            assert (ring.over, ring.up_to) == bounds
            assert ring.mean_diameter_deviation_upper == 0
            assert ring.mean_diameter_deviation_lower == lower
            assert ring.radial_runout == kea
            assert ring.runout_symbol == "Kea"


def test_iso492_outer_ring_first_group_includes_2_5() -> None:
    """NSK Table 8.2.2: 2.5 mm is included in the first group 2.5–6 (Normal Kea 15)."""
    ring = iso492_outer_ring("P0", 2.5)
    assert (ring.over, ring.up_to, ring.radial_runout) == (2.5, 6, 15)


@pytest.mark.parametrize(
    ("function", "name", "size", "covered"),
    [
        (iso492_inner_ring, "4", 250.001, "250 mm"),  # class 4 inner rings: up to 250 mm
        (iso492_inner_ring, "P2", 300, "250 mm"),  # class 2 inner rings: up to 250 mm
        (iso492_inner_ring, "5", 400.5, "400 mm"),  # class 5 inner rings: up to 400 mm
        (iso492_inner_ring, "normal", 500.001, "500 mm"),
        (iso492_inner_ring, "normal", 0.5, "500 mm"),
        (iso492_inner_ring, "6", 0, "500 mm"),
        (iso492_inner_ring, "6", -15, "500 mm"),
        (iso492_outer_ring, "4", 401, "400 mm"),  # class 4 outer rings: up to 400 mm
        (iso492_outer_ring, "normal", 2.4, "500 mm"),  # outer rings start at 2.5 mm
        (iso492_outer_ring, "5", 600, "500 mm"),
    ],
)
def test_iso492_size_not_tabulated(function, name: str, size: float, covered: str) -> None:
    """Sizes that NSK Tables 8.2.1/8.2.2 do not tabulate for the class (coverage per README)."""
    with pytest.raises(CatalogueError) as caught:
        function(name, size)
    message = str(caught.value)
    assert f"up to and including {covered}" in message
    assert caught.value.found == size


def test_iso492_not_tabulated_names_the_covering_classes() -> None:
    """A class-4 inner ring at 300 mm bore (NSK 8.2.1 stops class 4 at 250 mm): the message
    names the classes that do cover 300 mm (Normal, 6, 5)."""
    with pytest.raises(CatalogueError, match="classes normal, 6, 5 cover 300 mm"):
        iso492_inner_ring("P4", 300)


@pytest.mark.parametrize("bore", [math.nan, math.inf, "15", None, True])
def test_iso492_bad_size(bore: object) -> None:
    """A bore is a finite number of millimetres (NSK Table 8.2.1 is indexed by mm)."""
    with pytest.raises(CatalogueError):
        iso492_inner_ring("normal", bore)  # type: ignore[arg-type]


def test_iso492_unknown_class_in_lookup() -> None:
    """ISO 492 has no class 3; the ring look-up reports the class, not the size."""
    with pytest.raises(CatalogueError, match="unknown ISO 492 bearing class"):
        iso492_inner_ring("3", 15)


def test_iso492_table_bore_15() -> None:
    """`catalogue iso492 --bore 15 --json`, values of NSK Table 8.2.1 row 10–18."""
    table = iso492_table(15)
    assert table == {
        "catalogue": "iso492",
        "bore": 15,
        "range": [10, 18],
        "unit": "um",
        "classes": {
            "normal": {"kia": 10, "bore_deviation_upper": 0, "bore_deviation_lower": -8,
                       "aliases": ["P0", "ABEC1", "G", "0"]},
            "6": {"kia": 7, "bore_deviation_upper": 0, "bore_deviation_lower": -7,
                  "aliases": ["P6", "ABEC3", "E"]},
            "5": {"kia": 4, "bore_deviation_upper": 0, "bore_deviation_lower": -5,
                  "aliases": ["P5", "ABEC5", "D"]},
            "4": {"kia": 2.5, "bore_deviation_upper": 0, "bore_deviation_lower": -4,
                  "aliases": ["P4", "ABEC7", "C"]},
            "2": {"kia": 1.5, "bore_deviation_upper": 0, "bore_deviation_lower": -2.5,
                  "aliases": ["P2", "ABEC9", "B"]},
        },
    }  # fmt: skip
    assert type(table["classes"]["normal"]["kia"]) is int
    assert list(table["classes"]) == list(BEARING_CLASSES)
    json.dumps(table)  # serialisable as is


def test_iso492_table_nulls_where_a_class_is_not_tabulated() -> None:
    """NSK Table 8.2.1 at bore 300 mm (row 250–315): Normal Kia 50, 6 25, 5 13; classes 4 and 2
    are not tabulated above 250 mm and are reported with null values."""
    table = iso492_table(300)
    assert table["range"] == [250, 315]
    assert [table["classes"][name]["kia"] for name in BEARING_CLASSES] == [50, 25, 13, None, None]
    assert table["classes"]["4"]["bore_deviation_lower"] is None
    assert table["classes"]["4"]["aliases"] == ["P4", "ABEC7", "C"]


def test_iso492_table_first_group_and_errors() -> None:
    """NSK Table 8.2.1: 0.6 mm is in the first group (0.6–2.5, Normal Kia 10); bores outside
    0.6–500 mm are not tabulated by any class."""
    assert iso492_table(0.6)["range"] == [0.6, 2.5]
    assert iso492_table(0.6)["classes"]["normal"]["kia"] == 10
    for bore in (0.5, 500.5, -1):
        with pytest.raises(CatalogueError, match=r"from 0\.6 up to and including 500 mm"):
            iso492_table(bore)
