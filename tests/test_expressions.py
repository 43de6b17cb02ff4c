"""Tests of tolalloc.expressions, the affine arguments of chain transforms.

Reference: docs/reference.md, "Chains" (arguments are affine expressions of parameters
and numbers: ``la``, ``-lz2``, ``la - lz2``, ``2*lc + 5``, ``30 mm``, ``90 deg``; nothing is
evaluated as code) and the grammar in the module docstring. Expected coefficients and values
are hand computations, written next to each case.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from tolalloc.caps import MAX_MAGNITUDE
from tolalloc.errors import ProblemError
from tolalloc.expressions import Affine, parse_affine
from tolalloc.units import ANGLE_UNITS, LENGTH_UNITS, Quantity, Units


def _q(value: float, unit: str | None = None) -> Quantity:
    return Quantity(value, unit)


@pytest.mark.parametrize(
    ("text", "coefficients", "constants"),
    [
        # the documented examples
        ("la", {"la": 1}, []),
        ("-lz2", {"lz2": -1}, []),
        ("la - lz2", {"la": 1, "lz2": -1}, []),
        ("2*lc + 5", {"lc": 2}, [_q(5)]),
        ("30 mm", {}, [_q(30, "mm")]),
        ("90 deg", {}, [_q(90, "deg")]),
        # numbers: 1, 1.5, .5, 1e-3, 2E+2
        ("1", {}, [_q(1)]),
        ("1.5", {}, [_q(1.5)]),
        (".5", {}, [_q(0.5)]),
        ("1e-3", {}, [_q(0.001)]),
        ("2E+2", {}, [_q(200)]),
        ("7.", {}, [_q(7)]),
        # units directly after a number, with or without a space
        ("5um", {}, [_q(5, "um")]),
        ("5 µm", {}, [_q(5, "µm")]),
        ("5 μm", {}, [_q(5, "µm")]),  # Greek mu read as the micro sign
        ("18 arcsec", {}, [_q(18, "arcsec")]),
        ("1e-3rad", {}, [_q(0.001, "rad")]),
        ("2 in", {}, [_q(2, "in")]),
        # products and quotients with a bare number on one side
        ("2*lc", {"lc": 2}, []),
        ("lc*2", {"lc": 2}, []),
        ("2*30 mm", {}, [_q(60, "mm")]),  # 2 × 30 mm = 60 mm
        ("30 mm * 2", {}, [_q(60, "mm")]),
        ("30 mm / 4", {}, [_q(7.5, "mm")]),
        ("-(la - lz2)", {"la": -1, "lz2": 1}, []),
        ("(la+lb)/2", {"la": 0.5, "lb": 0.5}, []),
        ("(la + lb) / 2 - 1", {"la": 0.5, "lb": 0.5}, [_q(-1)]),
        ("la/4*2", {"la": 0.5}, []),  # left to right: (la/4)*2
        ("2*3*la", {"la": 6}, []),
        ("2*(3*la)", {"la": 6}, []),
        ("6/2/3*la", {"la": 1}, []),  # (6/2)/3 = 1
        ("2*-la", {"la": -2}, []),
        ("-2*la", {"la": -2}, []),
        ("la*-2", {"la": -2}, []),
        # precedence: * before +, unary minus binds tighter than *
        ("1 + 2*la", {"la": 2}, [_q(1)]),
        ("(1 + 2)*la", {"la": 3}, []),
        ("la - lb - lc", {"la": 1, "lb": -1, "lc": -1}, []),  # left to right
        ("la - (lb - lc)", {"la": 1, "lb": -1, "lc": 1}, []),
        ("--la", {"la": 1}, []),
        ("+la", {"la": 1}, []),
        ("-+-la", {"la": 1}, []),
        # merging and dropping zeros
        ("la + la", {"la": 2}, []),
        ("la - la", {}, []),
        ("la - la + lb", {"lb": 1}, []),
        ("0*la + lb", {"lb": 1}, []),
        ("5 - 5", {}, []),  # a bare zero constant is dropped
        ("la + 30 mm - 30 mm", {"la": 1}, [_q(0, "mm")]),  # kept: its unit has a kind
        ("la + 30 mm + 5 + 2 mm", {"la": 1}, [_q(32, "mm"), _q(5)]),
        ("(30 mm + 5)/2", {}, [_q(15, "mm"), _q(2.5)]),
        ("1e-3 rad + .5 deg", {}, [_q(0.001, "rad"), _q(0.5, "deg")]),
        # names: letters, digits, underscores; unit names are parameters where not after a number
        ("x_1 + _y + Z9", {"x_1": 1, "_y": 1, "Z9": 1}, []),
        ("2*m", {"m": 2}, []),
        ("deg", {"deg": 1}, []),
        ("2E+2*x_1 - 1.5*(x_1 + 3)", {"x_1": 198.5}, [_q(-4.5)]),  # 200 - 1.5; -1.5 × 3
        ("  la  ", {"la": 1}, []),
        ("la\t+\nlb", {"la": 1, "lb": 1}, []),
    ],
)
def test_valid_expressions(text: str, coefficients: dict, constants: list[Quantity]) -> None:
    """docs/reference.md, "Chains", and the module grammar; expected results by hand (comments)."""
    affine = parse_affine(text)
    assert dict(affine.coefficients) == pytest.approx(coefficients)
    assert len(affine.coefficients) == len(coefficients)
    assert [c.unit for c in affine.constants] == [c.unit for c in constants]
    assert [c.value for c in affine.constants] == pytest.approx([c.value for c in constants])
    assert all(value != 0 for _, value in affine.coefficients)


def test_order_of_names_is_first_appearance() -> None:
    """Names are reported in the order they first appear in the text."""
    affine = parse_affine("lz2 + 2*la - lz2*3 + lb")
    assert affine.names == ("lz2", "la", "lb")
    assert affine.coefficients == (("lz2", -2.0), ("la", 2.0), ("lb", 1.0))
    assert affine.coefficient("la") == 2.0
    assert affine.coefficient("nothing") == 0.0


def test_affine_is_a_value() -> None:
    """Two parses of the same text are equal and hashable (frozen dataclass)."""
    assert parse_affine("2*lc + 5") == parse_affine("2 * lc + 5")
    assert hash(parse_affine("la - 30 mm")) == hash(parse_affine("la-30mm"))
    assert parse_affine("la") == Affine(coefficients=(("la", 1.0),), constants=())


def test_kind_of_the_constants() -> None:
    """A unit after a number fixes the kind; bare numbers do not."""
    assert parse_affine("la + 30 mm").kind == "length"
    assert parse_affine("90 deg - g1").kind == "angle"
    assert parse_affine("2*lc + 5").kind is None
    assert parse_affine("la").kind is None


def test_constant_and_evaluate_by_hand() -> None:
    """Hand computations (internal units mm, rad):
    '2*lc + 5' in a file with length = "m": 2·lc + 5000 mm; at lc = 3 mm: 5006 mm.
    '2*lc + 5 + 1 in': + 25.4 mm = 5031.4 mm.
    '90 deg - g1 + 0.5' with angle = "deg": π/2 + 0.5·π/180 - g1; at g1 = 0.1 rad: 1.4795...
    """
    metres = Units(length="m")
    affine = parse_affine("2*lc + 5")
    assert affine.constant("length", metres) == 5000.0
    assert affine.evaluate({"lc": 3.0}, "length", metres) == 5006.0
    assert parse_affine("2*lc + 5 + 1 in").evaluate({"lc": 3.0}, "length", metres) == (
        pytest.approx(5031.4, rel=1e-15)
    )
    angle = parse_affine("90 deg - g1 + 0.5")
    expected = math.pi / 2 + 0.5 * math.pi / 180 - 0.1
    assert angle.evaluate({"g1": 0.1}, "angle", Units()) == pytest.approx(expected, rel=1e-15)
    # a bare constant takes the unit of the argument's kind: rad here
    assert parse_affine("0.5").constant("angle", Units(angle="rad")) == 0.5
    assert parse_affine("30 arcmin").constant("angle", Units()) == pytest.approx(math.pi / 360)
    assert parse_affine("la").constant("length", Units()) == 0.0


def test_evaluate_wrong_kind() -> None:
    """'30 mm' inside a rotation argument: a length where an angle is expected."""
    affine = parse_affine("g1 + 30 mm")
    with pytest.raises(ProblemError, match="'30 mm' is a length, but this value is an angle"):
        affine.evaluate({"g1": 0.0}, "angle", Units(), key="chains.E")
    with pytest.raises(ProblemError) as caught:
        affine.constant("angle", Units(), key="chains.E")
    assert caught.value.key == "chains.E"


def test_evaluate_missing_parameter() -> None:
    """A name that is not a parameter: error with the nearest parameter as suggestion."""
    with pytest.raises(ProblemError) as caught:
        parse_affine("2*lcc").evaluate({"lc": 1.0, "la": 2.0}, "length", Units(), key="chains.F")
    assert caught.value.key == "chains.F"
    assert caught.value.found == "lcc"
    assert caught.value.suggestion == "lc"


KEY = "chains.F"


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "empty expression"),
        ("   ", "empty expression"),
        ("la*lb", "the product 'la' * 'lb' at character 3 is not affine"),
        ("la/lc", "the quotient 'la' / 'lc' at character 3 is not affine"),
        ("2 mm * la", "the product '2 mm' * 'la' at character 6 is not affine"),
        ("la * 2 mm", "the product 'la' * '2 mm' at character 4 is not affine"),
        ("2 mm * 3 mm", "the product '2 mm' * '3 mm' at character 6 is not affine"),
        ("(la + 1)*(lb - 2)", "is not affine"),
        ("la/0", "division by zero: 'la' / '0' at character 3"),
        ("la/(1-1)", "division by zero: 'la' / '(1-1)' at character 3"),
        ("la / 0.0e3", "division by zero"),
        ("la/(2 mm)", "the quotient 'la' / '(2 mm)' at character 3 is not affine"),
        ("2/la", "the quotient '2' / 'la' at character 2 is not affine"),
        ("la $ 2", "unexpected character '$' at character 4"),
        ("la.b", "unexpected character '.' at character 3"),
        ("la,lb", "unexpected character ',' at character 3"),
        ("sin(g1)", "expected an operator between 'sin' and '(' at character 4"),
        ("(la + lb", "unbalanced parentheses: '(' at character 1 is never closed"),
        ("((la)", "unbalanced parentheses: '(' at character 1 is never closed"),
        ("la + lb)", "unbalanced parentheses: ')' at character 8 has no matching '('"),
        (")", "expected a number, a parameter or '(' at the start, found ')' at character 1"),
        ("la lb", "expected an operator between 'la' and 'lb' at character 4"),
        ("2 3", "expected an operator between '2' and '3' at character 3"),
        ("(la)(lb)", "expected an operator between ')' and '(' at character 5"),
        ("30 mm deg", "expected an operator between 'mm' and 'deg' at character 7"),
        ("1.2.3", "expected an operator between '1.2' and '.3' at character 4"),
        ("(la lb)", "expected an operator or ')' between 'la' and 'lb' at character 5"),
        ("la + * lb", "expected a number, a parameter or '(' after '+', found '*' at character 6"),
        ("la * / 2", "after '*', found '/' at character 6"),
        ("*la", "at the start, found '*' at character 1"),
        ("la +", "the expression ends after '+'"),
        ("la + (", "the expression ends after '('"),
        ("-", "the expression ends after '-'"),
        ("()", "empty parentheses at character 1"),
        ("la**2", "'**' at character 3: powers are not affine"),
        ("la^2", "'^' at character 3: powers are not affine"),
        ("2 la", "'la' after the number 2 at character 3 is not a unit"),
        ("30 mmm", "'mmm' after the number 30 at character 4 is not a unit"),
        ("30 MM", "'MM' after the number 30 at character 4 is not a unit"),
        ("30 mm + 90 deg", "cannot add '30 mm' (a length) and '90 deg' (an angle) at character 7"),
        ("g1 - (la + 1 in) + 2 deg", "cannot add"),
        ("90 deg - 1 mm", "cannot subtract '90 deg' (an angle) and '1 mm' (a length)"),
        ("µx + 1", "'µx' at character 1 is not a valid parameter name"),
        ("1e999", "the number '1e999' at character 1 is too large"),
        ("2 * 1e999 mm", "is too large"),
        ("la = 2", "unexpected character '=' at character 4"),
        ("__import__('os')", "unexpected character"),
    ],
)
def test_invalid_expressions(text: str, fragment: str) -> None:
    """Each invalid form is a ProblemError naming the key, the whole text and the position
    (1-based character index, counted by hand in each case)."""
    with pytest.raises(ProblemError) as caught:
        parse_affine(text, key=KEY)
    error = caught.value
    assert fragment in error.message, error.message
    assert error.key == KEY
    assert f"[{KEY}]" in str(error)
    assert error.found == text
    assert error.expected is not None and "affine expression" in error.expected
    if text.strip():
        assert "character" in error.message or "ends after" in error.message


def test_unknown_unit_suggestion() -> None:
    """'30 mmm': the nearest unit is suggested, and the product spelling is hinted."""
    with pytest.raises(ProblemError) as caught:
        parse_affine("30 mmm", key=KEY)
    assert caught.value.suggestion == "mm"
    with pytest.raises(ProblemError, match=r"for a product write '2\*la'"):
        parse_affine("2 la")


@pytest.mark.parametrize("text", [5, None, ["la"], b"la"])
def test_not_a_string(text: object) -> None:
    """A chain argument is text in the problem file."""
    with pytest.raises(ProblemError, match="must be a string") as caught:
        parse_affine(text, key=KEY)  # type: ignore[arg-type]
    assert caught.value.key == KEY


# --------------------------------------------------------------------------------------------
# Random affine expressions against a direct evaluation
# --------------------------------------------------------------------------------------------

NAMES = ("la", "lb", "g1", "x_2")
_SPACE = st.sampled_from(["", " "])


@st.composite
def _numbers(draw: st.DrawFn, nonzero: bool = False) -> tuple[str, float]:
    """A NUMBER token in one of the grammar's spellings, with its value."""
    integer = draw(st.integers(min_value=1 if nonzero else 0, max_value=999))
    style = draw(st.sampled_from(["int", "decimal", "leading-dot", "exponent", "EXPONENT"]))
    text = {
        "int": f"{integer}",
        "decimal": f"{integer}.25",
        "leading-dot": f".{integer:03d}",
        "exponent": f"{integer}e-2",
        "EXPONENT": f"{integer}E+1",
    }[style]
    value = float(text)
    if nonzero and value == 0:  # pragma: no cover - integer >= 1
        raise AssertionError
    return text, value


@st.composite
def _expressions(draw: st.DrawFn, kind: str, depth: int = 0) -> tuple[str, int, object]:
    """(text, precedence, evaluator) where evaluator(values, units) -> (value, magnitude).

    Precedence: 1 additive, 2 multiplicative, 3 unary, 4 atom. Children are parenthesised only
    where the grammar needs it, or at random.
    """
    leaves = ["name", "number", "quantity"]
    branches = ["add", "subtract", "left-scale", "right-scale", "divide", "negate", "group"]
    choice = draw(st.sampled_from(leaves if depth >= 4 else leaves + branches * 2))
    unit_table = LENGTH_UNITS if kind == "length" else ANGLE_UNITS

    def wrap(child: tuple[str, int, object], needed: int) -> str:
        text, precedence, _ = child
        if precedence < needed or (draw(st.booleans()) and draw(st.booleans())):
            return f"({text})"
        return text

    if choice == "name":
        name = draw(st.sampled_from(NAMES))
        return name, 4, lambda values, units: (values[name], abs(values[name]))
    if choice == "number":
        text, number = draw(_numbers())
        return (
            text,
            4,
            lambda values, units: (
                units.to_internal(number, kind),
                abs(units.to_internal(number, kind)),
            ),
        )
    if choice == "quantity":
        text, number = draw(_numbers())
        unit = draw(st.sampled_from(list(unit_table)))
        factor = unit_table[unit]
        return (
            f"{text}{draw(_SPACE)}{unit}",
            4,
            lambda values, units: (
                number * factor,
                abs(number * factor),
            ),
        )
    if choice in ("add", "subtract"):
        left = draw(_expressions(kind, depth + 1))
        right = draw(_expressions(kind, depth + 1))
        operator = "+" if choice == "add" else "-"
        sign = 1.0 if choice == "add" else -1.0
        text = f"{wrap(left, 1)}{draw(_SPACE)}{operator}{draw(_SPACE)}{wrap(right, 2)}"

        def evaluate_sum(values, units, left=left[2], right=right[2], sign=sign):
            a, magnitude_a = left(values, units)
            b, magnitude_b = right(values, units)
            return a + sign * b, magnitude_a + magnitude_b

        return text, 1, evaluate_sum
    if choice in ("left-scale", "right-scale", "divide"):
        child = draw(_expressions(kind, depth + 1))
        number_text, number = draw(_numbers(nonzero=choice == "divide"))
        space = draw(_SPACE)
        if choice == "left-scale":
            text = f"{number_text}{space}*{space}{wrap(child, 3)}"
        elif choice == "right-scale":
            text = f"{wrap(child, 2)}{space}*{space}{number_text}"
        else:
            text = f"{wrap(child, 2)}{space}/{space}{number_text}"
        factor = 1.0 / number if choice == "divide" else number

        def evaluate_scaled(values, units, child=child[2], factor=factor):
            a, magnitude = child(values, units)
            return a * factor, magnitude * abs(factor)

        return text, 2, evaluate_scaled
    if choice == "negate":
        child = draw(_expressions(kind, depth + 1))

        def evaluate_negated(values, units, child=child[2]):
            a, magnitude = child(values, units)
            return -a, magnitude

        return f"-{wrap(child, 3)}", 3, evaluate_negated
    child = draw(_expressions(kind, depth + 1))  # group
    return f"({child[0]})", 4, child[2]


#: Magnitudes well inside the model's largest (tolalloc.caps.MAX_MAGNITUDE, 1e12 mm or rad)
#: in any unit of a file: beyond it values are rejected, not evaluated.
REPRESENTABLE = MAX_MAGNITUDE / 1e4


@st.composite
def _cases(draw: st.DrawFn):
    kind = draw(st.sampled_from(["length", "angle"]))
    expression = draw(_expressions(kind))
    values = {
        name: draw(st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)) for name in NAMES
    }
    units = Units(
        length=draw(st.sampled_from(list(LENGTH_UNITS))),
        angle=draw(st.sampled_from(list(ANGLE_UNITS))),
    )
    return kind, expression, values, units


@given(_cases())
def test_random_affine_expressions(case) -> None:
    """Random expressions of the grammar (names, the five NUMBER spellings, units, + - * /,
    unary minus, parentheses) parse to an Affine whose value equals a direct evaluation of the
    expression tree, within rounding (relative to the sum of the magnitudes of the terms)."""
    kind, (text, _, evaluate), values, units = case
    affine = parse_affine(text, key="chains.random")
    expected, magnitude = evaluate(values, units)
    assume(magnitude < REPRESENTABLE)
    got = affine.evaluate(values, kind, units)
    assert math.isclose(got, expected, rel_tol=0.0, abs_tol=1e-12 * magnitude + 1e-300), (
        text,
        got,
        expected,
    )
    assert set(affine.names) <= set(NAMES)
    assert all(name in text for name in affine.names)
    assert all(coefficient != 0 for _, coefficient in affine.coefficients)


@given(_cases())
def test_random_affine_coefficients(case) -> None:
    """The coefficients and constant of the parsed Affine against the expression tree: the
    tree's value at 0 is the constant, and its value at the unit vector e_i minus that is the
    coefficient of name i (the tree is affine by construction)."""
    kind, (text, _, evaluate), _, units = case
    affine = parse_affine(text)
    zero = dict.fromkeys(NAMES, 0.0)
    constant, magnitude = evaluate(zero, units)
    # Values beyond the model's largest magnitude are rejected, as their own tests check.
    assume(magnitude < REPRESENTABLE)
    assert math.isclose(
        affine.constant(kind, units), constant, rel_tol=0.0, abs_tol=1e-12 * magnitude + 1e-300
    )
    for name in NAMES:
        at_unit, magnitude_unit = evaluate({**zero, name: 1.0}, units)
        assume(magnitude_unit < REPRESENTABLE)
        tolerance = 1e-12 * (magnitude + magnitude_unit) + 1e-300
        assert math.isclose(
            affine.coefficient(name), at_unit - constant, rel_tol=0.0, abs_tol=tolerance
        ), (text, name)
