"""Tests of tolalloc.units.

References: the SI / ISO 80000-3 definitions of the units (1 in = 25.4 mm exactly,
1° = π/180 rad, 1′ = π/10800 rad, 1″ = π/648000 rad) and docs/reference.md, "Units and values"
(the ``[units]`` table, ``"VALUE UNIT"`` strings). Expected numbers are hand computations.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tolalloc.errors import ProblemError
from tolalloc.units import (
    ANGLE_UNITS,
    LENGTH_UNITS,
    Quantity,
    Units,
    canonical_unit,
    format_number,
    parse_quantity,
    unit_kind,
)

# Hand-typed from the unit definitions: [mm per unit] and [rad per unit].
EXPECTED_LENGTH = {"mm": 1.0, "um": 0.001, "µm": 0.001, "m": 1000.0, "in": 25.4}
EXPECTED_ANGLE = {
    "deg": 0.017453292519943295,  # π/180
    "rad": 1.0,
    "mrad": 0.001,
    "urad": 0.000001,
    "µrad": 0.000001,
    "arcmin": 0.0002908882086657216,  # π/10800
    "arcsec": 4.84813681109536e-06,  # π/648000
}


def test_length_unit_factors() -> None:
    """mm per unit: 1 µm = 1e-3 mm, 1 m = 1000 mm, 1 in = 25.4 mm (exact, by definition)."""
    assert dict(LENGTH_UNITS) == EXPECTED_LENGTH


def test_angle_unit_factors() -> None:
    """rad per unit: 1° = π/180, 1′ = 1°/60, 1″ = 1′/60, milli and micro radians."""
    assert set(ANGLE_UNITS) == set(EXPECTED_ANGLE)
    for unit, factor in EXPECTED_ANGLE.items():
        assert ANGLE_UNITS[unit] == pytest.approx(factor, rel=1e-15), unit
    assert ANGLE_UNITS["arcmin"] * 60 == pytest.approx(ANGLE_UNITS["deg"], rel=1e-15)
    assert ANGLE_UNITS["arcsec"] * 3600 == pytest.approx(ANGLE_UNITS["deg"], rel=1e-15)
    assert 180 * ANGLE_UNITS["deg"] == pytest.approx(math.pi, rel=1e-15)


def test_unit_tables_are_read_only() -> None:
    """The tables are shared constants; mutating them must fail (units are fixed)."""
    with pytest.raises(TypeError):
        LENGTH_UNITS["ft"] = 304.8  # type: ignore[index]
    with pytest.raises(TypeError):
        ANGLE_UNITS["grad"] = math.pi / 200  # type: ignore[index]


@pytest.mark.parametrize("unit", list(EXPECTED_LENGTH))
def test_unit_kind_length(unit: str) -> None:
    """mm, um, m, in are length units (µm as the micro-sign spelling of um)."""
    assert unit_kind(unit) == "length"


@pytest.mark.parametrize("unit", list(EXPECTED_ANGLE))
def test_unit_kind_angle(unit: str) -> None:
    """deg, rad, mrad, urad, arcmin, arcsec are angle units."""
    assert unit_kind(unit) == "angle"


def test_greek_mu_is_the_micro_sign() -> None:
    """U+03BC (Greek mu, what keyboards type) reads as U+00B5 (micro sign, the table's key)."""
    assert canonical_unit("\u03bcm") == "\u00b5m"
    assert canonical_unit("\u03bcrad") == "\u00b5rad"
    assert unit_kind("\u03bcm") == "length"
    assert parse_quantity("5 \u03bcm") == Quantity(5, "\u00b5m")


@pytest.mark.parametrize(
    ("unit", "suggestion"),
    [("MM", "mm"), ("Deg", "deg"), ("mmm", "mm"), ("degs", "deg"), ("arcsecs", "arcsec"),
     ("radd", "rad"), ("furlong", None), ("", None)],
)  # fmt: skip
def test_unit_kind_unknown(unit: str, suggestion: str | None) -> None:
    """Only the documented units exist; units are case-sensitive; a close one is suggested."""
    with pytest.raises(ProblemError) as caught:
        unit_kind(unit, key="units.length")
    assert caught.value.key == "units.length"
    assert caught.value.found == unit
    assert caught.value.suggestion == suggestion


@pytest.mark.parametrize(
    ("units", "length", "angle"),
    [
        (Units(), 1.0, math.pi / 180),  # the defaults: mm and deg
        (Units("um", "rad"), 1e-3, 1.0),
        (Units("m", "arcsec"), 1000.0, math.pi / 648000),
        (Units("in", "mrad"), 25.4, 1e-3),
        (Units(length="µm", angle="arcmin"), 1e-3, math.pi / 10800),
    ],
)
def test_units_factor(units: Units, length: float, angle: float) -> None:
    """Internal units (mm, rad) per file unit, from the unit definitions."""
    assert units.factor("length") == pytest.approx(length, rel=1e-15)
    assert units.factor("angle") == pytest.approx(angle, rel=1e-15)


def test_units_conversion_by_hand() -> None:
    """Hand computations: 2 in = 50.8 mm; 0.005° = 8.7266e-5 rad; 18″ = 8.7266e-5 rad too."""
    inches = Units(length="in", angle="arcsec")
    assert inches.to_internal(2.0, "length") == pytest.approx(50.8, rel=1e-15)
    assert inches.from_internal(50.8, "length") == pytest.approx(2.0, rel=1e-15)
    assert Units().to_internal(0.005, "angle") == pytest.approx(8.726646259971648e-05, rel=1e-14)
    assert inches.to_internal(18.0, "angle") == pytest.approx(8.726646259971648e-05, rel=1e-14)
    assert Units().from_internal(math.pi / 2, "angle") == pytest.approx(90.0, rel=1e-15)
    assert Units().unit("length") == "mm"
    assert Units().unit("angle") == "deg"


@given(
    st.floats(min_value=-1e9, max_value=1e9, allow_nan=False),
    st.sampled_from(list(EXPECTED_LENGTH)),
    st.sampled_from(list(EXPECTED_ANGLE)),
)
def test_units_round_trip(value: float, length: str, angle: str) -> None:
    """from_internal inverts to_internal (x * f / f == x up to one rounding)."""
    units = Units(length, angle)
    for kind in ("length", "angle"):
        back = units.from_internal(units.to_internal(value, kind), kind)
        assert back == pytest.approx(value, rel=1e-15, abs=1e-300)


def test_units_bad_kind_is_a_programming_error() -> None:
    """'mass' is not a kind of tolalloc value (only lengths and angles exist)."""
    with pytest.raises(ValueError, match="kind must be"):
        Units().factor("mass")  # type: ignore[arg-type]


def test_units_from_mapping() -> None:
    """The `[units]` table: length = "mm", angle = "deg"; missing keys keep the defaults."""
    assert Units.from_mapping({"length": "mm", "angle": "deg"}) == Units()
    assert Units.from_mapping({}) == Units("mm", "deg")
    assert Units.from_mapping(None) == Units()
    assert Units.from_mapping({"angle": "rad"}) == Units("mm", "rad")
    assert Units.from_mapping({"length": "um"}) == Units("um", "deg")


@pytest.mark.parametrize(
    ("mapping", "key", "suggestion", "text"),
    [
        ({"length": "deg"}, "units.length", None, "'deg' is an angle unit, not a length unit"),
        ({"angle": "mm"}, "units.angle", None, "'mm' is a length unit, not an angle unit"),
        ({"length": "mmm"}, "units.length", "mm", "unknown length unit"),
        ({"angle": "degree"}, "units.angle", "deg", "unknown angle unit"),
        ({"lenght": "mm"}, "units.lenght", "length", "unknown key"),
        ({"angles": "deg"}, "units.angles", "angle", "unknown key"),
        ({"time": "s"}, "units.time", None, "unknown key"),
        ({"length": 1}, "units.length", None, "must be a unit name"),
        ({"angle": None}, "units.angle", None, "must be a unit name"),
    ],
)
def test_units_from_mapping_errors(
    mapping: dict, key: str, suggestion: str | None, text: str
) -> None:
    """Exit code 2: the message names the key path, what was found and expected."""
    with pytest.raises(ProblemError) as caught:
        Units.from_mapping(mapping)
    error = caught.value
    assert error.key == key
    assert error.suggestion == suggestion
    assert text in str(error)
    assert f"[{key}]" in str(error)


def test_units_from_mapping_not_a_table() -> None:
    """`[units]` is a table, not a string."""
    with pytest.raises(ProblemError) as caught:
        Units.from_mapping("mm", key="units")  # type: ignore[arg-type]
    assert caught.value.key == "units"


def test_units_from_mapping_key_prefix() -> None:
    """The key path starts at the given table key (a study may nest the problem)."""
    with pytest.raises(ProblemError) as caught:
        Units.from_mapping({"length": "deg"}, key="problem.units")
    assert caught.value.key == "problem.units.length"


def test_units_constructor_validates() -> None:
    """Units("deg", ...) is the same mistake as `length = "deg"` in the file."""
    with pytest.raises(ProblemError) as caught:
        Units(length="deg")
    assert caught.value.key == "units.length"
    with pytest.raises(ProblemError):
        Units(angle="furlong")


# --------------------------------------------------------------------------------------------
# Quantities
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("raw", "value", "unit"),
    [
        (30, 30.0, None),  # a bare number is in the file's units
        (2.5, 2.5, None),
        (-7, -7.0, None),
        ("30 mm", 30.0, "mm"),  # the documented examples
        ("0.005 deg", 0.005, "deg"),
        ("18 arcsec", 18.0, "arcsec"),
        ("5 um", 5.0, "um"),
        ("30mm", 30.0, "mm"),
        ("-0.005 deg", -0.005, "deg"),
        ("1e-3 rad", 0.001, "rad"),
        (" 2.5 µm ", 2.5, "µm"),
        ("+.5 in", 0.5, "in"),
        ("2E+2 urad", 200.0, "urad"),
        ("7.  mrad", 7.0, "mrad"),
        ("1 m", 1.0, "m"),
        ("3 arcmin", 3.0, "arcmin"),
    ],
)
def test_parse_quantity(raw: object, value: float, unit: str | None) -> None:
    """Values: numbers and "VALUE UNIT" strings."""
    quantity = parse_quantity(raw)
    assert quantity == Quantity(value, unit)
    assert type(quantity.value) is float


@pytest.mark.parametrize(
    ("raw", "text"),
    [
        (True, "not a value"),  # a TOML boolean is not a number
        (False, "not a value"),
        (None, "not a value"),
        ([30, "mm"], "not a value"),
        ({"value": 30}, "not a value"),
        (math.nan, "finite"),
        (math.inf, "finite"),
        (-math.inf, "finite"),
        ("nan mm", "cannot read"),
        ("inf deg", "cannot read"),
        ("1e999 mm", "finite"),
        ("30", "has no unit"),
        ("", "cannot read"),
        ("mm", "cannot read"),
        ("30 mm 2", "cannot read"),
        ("30 mm deg", "cannot read"),
        ("3,5 mm", "cannot read"),
        ("- 5 mm", "cannot read"),
        ("30 mmm", "unknown unit"),
        ("30 MM", "unknown unit"),
        ("1/2 in", "cannot read"),
        ("2*lc", "cannot read"),
    ],
)
def test_parse_quantity_errors(raw: object, text: str) -> None:
    """Anything but a finite number or a "VALUE UNIT" string is an input error."""
    with pytest.raises(ProblemError) as caught:
        parse_quantity(raw, key="parameters.la.value")
    error = caught.value
    assert text in error.message
    assert error.key == "parameters.la.value"
    assert error.found is raw or error.found == raw or (isinstance(raw, float) and math.isnan(raw))
    if text == "unknown unit":  # then the units are what is expected
        assert error.expected is not None
        assert "a length unit (mm, um, µm, m, in)" in error.expected
        assert "an angle unit (deg, rad" in error.expected
    else:
        assert error.expected == 'a number or a string "VALUE UNIT" such as "30 mm"'


def test_parse_quantity_unknown_unit_suggests() -> None:
    """A misspelt unit suggests the whole corrected value: '30 mmm' -> '30 mm'."""
    with pytest.raises(ProblemError) as caught:
        parse_quantity("30 mmm")
    assert caught.value.suggestion == "30 mm"


_SPACINGS = st.sampled_from(["", " ", "  ", "\t"])


@given(
    value=st.floats(allow_nan=False, allow_infinity=False),
    unit=st.sampled_from([*EXPECTED_LENGTH, *EXPECTED_ANGLE]),
    style=st.sampled_from(["repr", "e", "f", "g"]),
    before=_SPACINGS,
    between=_SPACINGS,
    after=_SPACINGS,
)
def test_parse_quantity_round_trip(
    value: float, unit: str, style: str, before: str, between: str, after: str
) -> None:
    """Formatted numbers (Python's repr, %e, %f, %g) read back to float(text) exactly."""
    text = {"repr": repr(value), "e": f"{value:.12e}", "f": f"{value:.6f}", "g": f"{value:g}"}[
        style
    ]
    quantity = parse_quantity(f"{before}{text}{between}{unit}{after}")
    assert quantity.value == float(text)
    assert quantity.unit == unit
    assert quantity.kind == ("length" if unit in EXPECTED_LENGTH else "angle")


@given(st.one_of(st.integers(min_value=-(10**15), max_value=10**15), st.floats(
    allow_nan=False, allow_infinity=False)))  # fmt: skip
def test_parse_quantity_numbers(value: float) -> None:
    """A finite int or float is a bare number of that value."""
    quantity = parse_quantity(value)
    assert quantity == Quantity(float(value), None)
    assert quantity.kind is None


def test_quantity_to_internal() -> None:
    """Hand computations: 30 mm = 30 mm; 5 um = 0.005 mm; 90 deg = π/2 rad; a bare 2 in a file
    with length = "in" is 50.8 mm, and a bare 0.005 with angle = "deg" is 8.7266e-5 rad."""
    units = Units(length="in", angle="deg")
    assert Quantity(30, "mm").to_internal("length", units) == 30.0
    assert Quantity(5, "um").to_internal("length", units) == pytest.approx(0.005, rel=1e-15)
    assert Quantity(90, "deg").to_internal("angle", units) == pytest.approx(math.pi / 2)
    assert Quantity(18, "arcsec").to_internal("angle", units) == pytest.approx(
        8.726646259971648e-05, rel=1e-14
    )
    assert Quantity(2).to_internal("length", units) == pytest.approx(50.8, rel=1e-15)
    assert Quantity(0.005).to_internal("angle", units) == pytest.approx(
        8.726646259971648e-05, rel=1e-14
    )


@pytest.mark.parametrize(
    ("quantity", "kind", "text"),
    [
        (Quantity(30, "mm"), "angle", "'30 mm' is a length, but this value is an angle"),
        (Quantity(90, "deg"), "length", "'90 deg' is an angle, but this value is a length"),
        (Quantity(0.5, "arcsec"), "length", "'0.5 arcsec' is an angle"),
    ],
)
def test_quantity_wrong_kind(quantity: Quantity, kind: str, text: str) -> None:
    """A parameter is a length or an angle; a unit of the other kind is an error."""
    with pytest.raises(ProblemError) as caught:
        quantity.to_internal(kind, Units(), key="parameters.g1.value")  # type: ignore[arg-type]
    assert text in str(caught.value)
    assert caught.value.key == "parameters.g1.value"


def test_quantity_validation_and_text() -> None:
    """Quantity checks its unit and value; str() writes it back as in a file."""
    assert str(Quantity(30, "mm")) == "30 mm"
    assert str(Quantity(-0.005, "deg")) == "-0.005 deg"
    assert str(Quantity(2.5)) == "2.5"
    assert Quantity(5, "\u03bcm").unit == "\u00b5m"
    with pytest.raises(ProblemError):
        Quantity(1, "furlong")
    with pytest.raises(ProblemError):
        Quantity(math.nan, "mm")
    with pytest.raises(ProblemError):
        Quantity(True, "mm")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("value", "text"), [(30.0, "30"), (-2.0, "-2"), (0.005, "0.005"), (1e-6, "1e-06"),
                        (2.5, "2.5"), (1e20, "1e+20")]
)  # fmt: skip
def test_format_number(value: float, text: str) -> None:
    """Shortest text of a number, integral values without '.0' (reads like the file)."""
    assert format_number(value) == text
