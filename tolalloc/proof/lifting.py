"""Trigonometric lifting: a function of joint angles written in the ``(cos, sin)`` of each.

A serial chain's sensitivities are sums of products of the entries of its elementary
rotations: each revolute variable ``q`` enters through ``cos(q + r)`` and ``sin(q + r)`` (``r``
free of the motion variables; sums like ``q1 + q2`` in one rotation included), each prismatic
variable affinely. :func:`lift_angles` rewrites a CasADi function of the motion variables into
one of the lifted inputs, ``(c, s)`` for each angle variable and the variable itself for each
linear one, by the angle-addition identities

    cos(q + r) = c cos r - s sin r,    sin(q + r) = s cos r + c sin r,

so that the lifted function equals the original on the circle ``c = cos q, s = sin q``. It then
proves, from the expression graph, that the result is *multiaffine*: affine in each variable's
group of lifted inputs (its derivative with respect to the group does not depend on the group).
Where either step fails (a variable inside another operation than an angle sum, a coefficient
other than +-1 in front of an angle, a product of two terms that both turn with one variable),
there is no lifted form and the caller keeps its other bounds.

What this proves
----------------
A function convex in each group separately (a norm or an absolute value of a multiaffine
function is) takes its largest value over a product of polygons at a combination of their
vertices; polygons around each angle's arc (:func:`~tolalloc.proof.reach.arc_polygon`) and the
end points of each linear variable's interval therefore give bounds of the largest value over a
box of the motion variables without the dependency loss of interval arithmetic, and with an
excess that shrinks with the square of the arcs' widths.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

__all__ = ["Lifted", "lift_angles"]

ANGLE, LINEAR = "angle", "linear"


@dataclass(frozen=True)
class Lifted:
    """A function of the motion variables written multiaffinely in lifted inputs.

    Attributes
    ----------
    function
        ``casadi.Function`` of the lifted inputs (one vector input) with the original output.
    kinds
        Per motion variable: ``"angle"`` (two lifted inputs, its cos and sin), ``"linear"``
        (one, the variable itself) or ``None`` (the function does not depend on it: no input).
    offsets
        Per motion variable, the position of its first lifted input (-1 when it has none).
    """

    function: Any
    kinds: tuple[str | None, ...]
    offsets: tuple[int, ...]


class _Affine:
    """A value ``sum_k coefficient_k q_k + rest`` with constant coefficients, ``rest`` free of
    the motion variables (an SX expression)."""

    __slots__ = ("coefficients", "rest")

    def __init__(self, coefficients: dict[int, float], rest: Any) -> None:
        self.coefficients = coefficients
        self.rest = rest


class _NotLiftable(Exception):
    pass


class _Lifter:
    def __init__(self, n: int) -> None:
        import casadi as ca

        self.ca = ca
        self.n = n
        self.uses: dict[int, str] = {}
        self.cos = [ca.SX.sym(f"c{k}") for k in range(n)]
        self.sin = [ca.SX.sym(f"s{k}") for k in range(n)]
        self.linear = [ca.SX.sym(f"x{k}") for k in range(n)]

    def use(self, k: int, how: str) -> None:
        if self.uses.setdefault(k, how) != how:
            raise _NotLiftable(f"variable {k} enters both as an angle and linearly")

    def value(self, v: Any) -> Any:
        """The lifted SX of a value (an affine value uses its variables linearly)."""
        if not isinstance(v, _Affine):
            return v
        out = v.rest
        for k, a in v.coefficients.items():
            self.use(k, LINEAR)
            out = out + a * self.linear[k]
        return out

    def trig(self, op: int, v: _Affine) -> Any:
        ca = self.ca
        cos_r, sin_r = ca.cos(v.rest), ca.sin(v.rest)
        for k, a in v.coefficients.items():
            if a not in (1.0, -1.0):
                raise _NotLiftable(f"variable {k} enters an angle with coefficient {a}")
            self.use(k, ANGLE)
            c, s = self.cos[k], a * self.sin[k]
            cos_r, sin_r = c * cos_r - s * sin_r, s * cos_r + c * sin_r
        return cos_r if op == ca.OP_COS else sin_r

    def unary(self, op: int, a: Any) -> Any:
        ca = self.ca
        if isinstance(a, _Affine):
            if not a.coefficients:
                return _Affine({}, ca.SX.unary(op, a.rest))
            if op == ca.OP_NEG:
                return _Affine({k: -c for k, c in a.coefficients.items()}, -a.rest)
            if op == ca.OP_TWICE:
                return _Affine({k: 2 * c for k, c in a.coefficients.items()}, 2 * a.rest)
            if op == ca.OP_ASSIGN:
                return a
            if op in (ca.OP_SIN, ca.OP_COS):
                return self.trig(op, a)
        return ca.SX.unary(op, self.value(a))

    def binary(self, op: int, a: Any, b: Any) -> Any:
        ca = self.ca
        if isinstance(a, _Affine) and isinstance(b, _Affine):
            if not a.coefficients and not b.coefficients:
                return _Affine({}, ca.SX.binary(op, a.rest, b.rest))
            if op in (ca.OP_ADD, ca.OP_SUB):
                sign = 1.0 if op == ca.OP_ADD else -1.0
                coefficients = dict(a.coefficients)
                for k, c in b.coefficients.items():
                    total = coefficients.get(k, 0.0) + sign * c
                    if Fraction(total) != Fraction(coefficients.get(k, 0.0)) + sign * Fraction(c):
                        return ca.SX.binary(op, self.value(a), self.value(b))
                    coefficients[k] = total
                return _Affine({k: c for k, c in coefficients.items() if c != 0.0},
                               ca.SX.binary(op, a.rest, b.rest))
            scaled = _scaled(op, a, b)
            if scaled is not None:
                return scaled
        return ca.SX.binary(op, self.value(a), self.value(b))


def _scaled(op: int, a: _Affine, b: _Affine) -> _Affine | None:
    """``a * b`` as an affine value when one side is a numeric constant and every new
    coefficient is exact (else None: the product is then taken as it is)."""
    import casadi as ca

    if op != ca.OP_MUL:
        return None
    for x, y in ((a, b), (b, a)):
        if not x.coefficients and x.rest.is_constant():
            factor = float(x.rest)
            coefficients = {k: c * factor for k, c in y.coefficients.items()}
            if all(Fraction(c) * Fraction(factor) == Fraction(coefficients[k])
                   for k, c in y.coefficients.items()):
                return _Affine({k: c for k, c in coefficients.items() if c != 0.0},
                               y.rest * factor)
    return None


def lift_angles(function: Any) -> Lifted | None:
    """The multiaffine lifted form of ``function`` (one input: the motion variables), or None.

    Parameters
    ----------
    function
        ``casadi.Function`` with one input ``q (d,)`` and one output.

    Returns
    -------
    Lifted or None
        None when a variable enters otherwise than through angle sums or affinely, or when the
        rewritten function is not proven affine in each variable's lifted inputs.
    """
    import casadi as ca

    if not function.is_a("SXFunction"):
        function = function.expand()
    n = int(function.numel_in(0))
    lifter = _Lifter(n)
    work: dict[int, Any] = {}
    out = [ca.SX(0.0)] * int(function.numel_out(0))
    in_index = [int(k) for k in function.sparsity_in(0).find()]
    out_index = [int(k) for k in function.sparsity_out(0).find()]
    try:
        for k in range(function.n_instructions()):
            op = function.instruction_id(k)
            args = [int(a) for a in function.instruction_input(k)]
            outs = [int(o) for o in function.instruction_output(k)]
            if op == ca.OP_INPUT:
                work[outs[0]] = _Affine({in_index[args[1]]: 1.0}, ca.SX(0.0))
            elif op == ca.OP_CONST:
                work[outs[0]] = _Affine({}, ca.SX(function.instruction_constant(k)))
            elif op == ca.OP_OUTPUT:
                out[out_index[outs[1]]] = lifter.value(work[args[0]])
            elif len(args) == 1:
                work[outs[0]] = lifter.unary(op, work[args[0]])
            else:
                work[outs[0]] = lifter.binary(op, work[args[0]], work[args[1]])
    except _NotLiftable:
        return None
    return _assemble(function, lifter, out)


def _assemble(function: Any, lifter: _Lifter, out: Sequence[Any]) -> Lifted | None:
    import casadi as ca

    kinds: list[str | None] = []
    offsets: list[int] = []
    inputs: list[Any] = []
    groups: list[Any] = []
    for k in range(lifter.n):
        how = lifter.uses.get(k)
        kinds.append(how)
        offsets.append(len(inputs) if how else -1)
        group = ([lifter.cos[k], lifter.sin[k]] if how == ANGLE
                 else [lifter.linear[k]] if how == LINEAR else [])
        inputs += group
        if group:
            groups.append(ca.vertcat(*group))
    expression = ca.vertcat(*out)
    for group in groups:
        if ca.depends_on(ca.jacobian(expression, group), group):
            return None
    shape = ca.reshape(expression, function.size1_out(0), function.size2_out(0))
    lifted = ca.Function(f"{function.name()}_lifted",
                         [ca.vertcat(*inputs) if inputs else ca.SX.sym("none", 0)], [shape])
    return Lifted(lifted, tuple(kinds), tuple(offsets))
