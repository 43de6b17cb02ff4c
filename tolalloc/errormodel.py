"""The exact first-order error model, by CasADi automatic differentiation.

The chains become CasADi SX expressions once per problem; every output's error rows (a point's
x, y, z; a frame's small rotation; a line's change of direction; a twist; a distance) are
differentiated exactly with respect to the toleranced parameters. The resulting function of the
full parameter vector is mapped over many poses at once, so no Python loop runs over poses.

Internal units: lengths in mm, angles in rad; the Jacobian is in internal output units per
internal parameter unit (see :meth:`ErrorModel.unit_scale` for the file's units).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .caches import BoundedTable
from .chain import Transform, elementary_matrix
from .compiled import MappedFunction
from .problem import VECTOR_COMPONENTS, Output, Problem, QuantityKind, component_quantity

if TYPE_CHECKING:
    from .closure import Closure

#: Names of each output kind's error rows.
ROW_NAMES: dict[str, tuple[str, ...]] = {
    "point": ("x", "y", "z"),
    "frame": ("rx", "ry", "rz"),
    "line": ("angle_x", "angle_y", "angle_z"),
    "twist": ("dx", "dy", "dz", "rx", "ry", "rz"),
    "distance": ("d",),
}


@dataclass(frozen=True)
class Row:
    """One scalar error row of an output."""

    output: str
    name: str
    quantity: QuantityKind


@dataclass(frozen=True)
class Component:
    """An output component: a single row, or a 3-row vector whose length is the error."""

    output: str
    name: str
    rows: tuple[int, ...]
    quantity: QuantityKind

    @property
    def is_vector(self) -> bool:
        return len(self.rows) > 1

    @property
    def label(self) -> str:
        return f"{self.output}.{self.name}"


def kinematics_key(problem: Problem) -> tuple[Any, ...]:
    """What the CasADi functions depend on: chains, outputs and which parameters vary.

    Problems with the same key (e.g. study cases that change limits, sizes or nominal values)
    share one :class:`ErrorModel`.
    """
    chains = tuple(
        (name, tuple((t.kind, t.argument) for t in transforms))
        for name, transforms in sorted(problem.chains.items())
    )
    parameters = tuple((p.name, p.quantity, p.tolerance is not None, p.is_motion)
                       for p in problem.parameters)
    outputs = tuple((o.name, o.kind, o.chains) for o in problem.outputs)
    if problem.loops:  # the loops and the roles of their variables
        roles = tuple(p.joint for p in problem.parameters)
        return (chains, parameters, outputs, problem.units, problem.loops, roles)
    return (chains, parameters, outputs, problem.units)


class _SymbolicChains:
    """The chains as CasADi SX expressions of the parameter vector ``x`` (each chain's end
    transform built once, so that every output shares its subexpressions)."""

    def __init__(self, ca: Any, problem: Problem, x: Any) -> None:
        self.ca = ca
        self.problem = problem
        self.symbols = {name: x[i] for i, name in enumerate(problem.parameter_names)}
        self.cache: dict[str, Any] = {}

    def argument(self, transform: Transform) -> Any:
        """The transform's argument: its constant plus its parameters' terms [mm or rad]."""
        value: Any = transform.argument.constant(transform.quantity, self.problem.units)
        for name, coefficient in transform.argument.coefficients:
            value = value + coefficient * self.symbols[name]
        return value

    def elementary_of(self, transform: Transform) -> Any:
        """The transform's 4 x 4 homogeneous matrix (SX)."""
        ca = self.ca
        elementary = elementary_matrix(transform.kind, self.argument(transform), ca)
        return ca.vertcat(*[ca.horzcat(*r) for r in elementary])

    def transform_of(self, chain: str) -> Any:
        """The chain's end transform (SX, 4 x 4), the product of its elementary matrices."""
        if chain not in self.cache:
            matrix = self.ca.SX.eye(4)
            for transform in self.problem.chains[chain]:
                matrix = self.ca.mtimes(matrix, self.elementary_of(transform))
            self.cache[chain] = matrix
        return self.cache[chain]


class ErrorModel:
    """Exact sensitivities of every output row to every toleranced parameter.

    Parameters
    ----------
    problem
        The validated problem. Only its kinematics are used; the nominal values enter through
        the pose vectors, so one model serves every problem with the same :func:`kinematics_key`.
    """

    def __init__(self, problem: Problem) -> None:
        import casadi as ca

        self.key = kinematics_key(problem)
        self.parameter_names: tuple[str, ...] = problem.parameter_names
        self.parameter_quantities: tuple[QuantityKind, ...] = tuple(
            p.quantity for p in problem.parameters
        )
        self.toleranced: tuple[int, ...] = tuple(
            i for i, p in enumerate(problem.parameters) if p.tolerance is not None
        )
        self.motion: tuple[int, ...] = tuple(
            i for i, p in enumerate(problem.parameters) if p.is_motion
        )
        self.units = problem.units
        #: The outputs and the transforms of the chains they use (for the structure of serial
        #: chains that the proofs exploit, :mod:`tolalloc.serial`).
        self.outputs: tuple[Output, ...] = problem.outputs
        self.chains: dict[str, tuple[Transform, ...]] = {
            c: problem.chains[c] for o in problem.outputs for c in o.chains}
        n = len(self.parameter_names)
        x = ca.SX.sym("x", n)
        symbolic = _SymbolicChains(ca, problem, x)
        self._x = x
        toleranced = ca.vertcat(*[x[i] for i in self.toleranced]) if self.toleranced else None
        #: The loop closures of a closed-loop mechanism (None for serial chains).
        self.closure: Closure | None = None
        differentiated, names_differentiated = toleranced, self.toleranced_names
        if problem.loops:
            differentiated, names_differentiated = self._with_loops(
                problem, x, toleranced, symbolic.transform_of)
        rows, components, blocks = self._rows_and_blocks(ca, problem, symbolic, differentiated,
                                                         names_differentiated)
        self.rows: tuple[Row, ...] = tuple(rows)
        self.components: tuple[Component, ...] = tuple(components)
        jacobian = ca.vertcat(*blocks) if blocks else ca.SX(len(rows), 0)
        self._functions: dict[str, MappedFunction] = {}
        if self.closure is not None:
            jacobian = self._implicit(ca, x, jacobian, toleranced)
        self._jacobian_sx = jacobian
        #: CasADi SX function x (n,) -> vec(J) (rows * toleranced, column-major).
        self.jacobian_function = ca.Function("jacobian", [x], [ca.densify(ca.vec(jacobian))])
        ends = [ca.vec(symbolic.transform_of(c)) for c in sorted({c for o in problem.outputs
                                                                   for c in o.chains})]
        self.chain_names: tuple[str, ...] = tuple(sorted({c for o in problem.outputs
                                                          for c in o.chains}))
        #: CasADi SX function x (n,) -> stacked vec(T) of every output chain's end (16 each).
        self.kinematics_function = ca.Function("kinematics", [x], [ca.densify(ca.vertcat(*ends))])
        self._functions["jacobian"] = MappedFunction(self.jacobian_function, "jacobian")
        self._functions["kinematics"] = MappedFunction(self.kinematics_function, "kinematics")

    def _rows_and_blocks(self, ca: Any, problem: Problem, symbolic: _SymbolicChains,
                         differentiated: Any, names: Sequence[str],
                         ) -> tuple[list[Row], list[Component], list[Any]]:
        """Every output's error rows, its components and its Jacobian block (none if nothing
        is differentiated), in the order of the outputs."""
        rows: list[Row] = []
        components: list[Component] = []
        blocks: list[Any] = []
        for output in problem.outputs:
            start = len(rows)
            row_names = ROW_NAMES[output.kind]
            rows.extend(Row(output.name, r, component_quantity(output.kind, r))
                        for r in row_names)
            if differentiated is not None:
                if output.kind in ("twist", "frame"):
                    blocks.append(self._differential_transform(
                        ca, problem.chains[output.chains[0]], symbolic.argument,
                        symbolic.elementary_of, output.kind, names))
                else:
                    blocks.append(self._output_rows(ca, output.kind, output.chains,
                                                    symbolic.transform_of, differentiated))
            for component in output.components:
                if (output.kind, component) in VECTOR_COMPONENTS:
                    index: tuple[int, ...] = (start, start + 1, start + 2)
                else:
                    index = (start + row_names.index(component),)
                components.append(
                    Component(output.name, component, index, rows[index[0]].quantity)
                )
        return rows, components, blocks

    def _with_loops(self, problem: Problem, x: Any, toleranced: Any,
                    transform_of: Any) -> tuple[Any, tuple[str, ...]]:
        """Set up the loops (:mod:`tolalloc.closure`): what the outputs are differentiated by.

        The implicit model needs the outputs' derivatives by the passive variables as well as
        by the toleranced parameters: both, in that order, and their names.
        """
        import casadi as ca

        from .closure import Closure

        self.closure = Closure(problem, x, transform_of)
        passive = [x[i] for i in self.closure.passive]
        differentiated = ca.vertcat(*([toleranced] if toleranced is not None else []), *passive)
        return differentiated, (*self.toleranced_names,
                                *(self.parameter_names[i] for i in self.closure.passive))

    def _implicit(self, ca: Any, x: Any, explicit: Any, toleranced: Any) -> Any:
        """The implicit Jacobian from the outputs' explicit derivatives ``(rows, k + passive)``,
        and the compiled function that solves the loops and evaluates it.

        The compiled function starts with the Newton steps of the nominal loops (from a
        predicted start, :meth:`tolalloc.closure.Closure.starts`), so that a pose solved in
        those steps (almost every pose) costs one pass.
        """
        from .closure import CSE, THREADS

        closure = self.closure
        assert closure is not None
        k = len(self.toleranced)
        jacobian, condition = closure.implicit_jacobian(ca, explicit[:, :k], explicit[:, k:],
                                                        toleranced)
        #: x (n,) -> [vec(J), condition number of the loops] at a solved vector (SX).
        self._implicit_function = ca.Function("implicit", [x], [ca.densify(ca.vec(jacobian)),
                                                                condition])
        start = ca.SX.sym("start", x.shape[0])
        solved, scaled = closure.newton_steps(ca, start)
        at_solution = self._implicit_function(solved)
        #: start (n,) -> [vec(J), condition, scaled residual, unknowns] after the Newton steps.
        self._functions["closure"] = MappedFunction(ca.Function(
            "closure", [start], [*at_solution, scaled, solved[list(closure.unknowns)]], CSE),
            "closure", THREADS)
        return jacobian

    def _differential_transform(self, ca: Any, transforms: Sequence[Transform], argument: Any,
                                elementary_of: Any, kind: str, names: Sequence[str]) -> Any:
        """Rows of the differential transform ``sum_j (dT/da_j) T^-1 Da_j`` (twist or frame).

        The paper's eq. 7-12: ``dT/da = P Q P^-1 T`` with ``P`` the chain before the
        transform that ``a`` enters and ``Q`` its generator, so each column is the transform's
        unit twist carried to the base frame: a translation along axis ``e`` of frame ``P``
        gives ``d = R_P e``; a rotation about it gives ``delta = R_P e`` and ``d = p_P x
        (R_P e)``. This is the exact derivative (the same numbers as differentiating ``T``),
        written so that each column depends only on the transforms before its parameter: the
        interval bounds of the certification then see no spurious dependence. ``names`` are the
        parameters of the columns (the toleranced ones; for loops the passive ones too).
        """
        position = {name: k for k, name in enumerate(names)}
        columns = [ca.SX.zeros(6, 1) for _ in position]
        prefix = ca.SX.eye(4)
        for transform in transforms:
            rotation, origin = prefix[0:3, 0:3], prefix[0:3, 3]
            axis = rotation[:, "xyz".index(transform.kind[1])]
            if transform.kind[0] == "t":
                unit_twist = ca.vertcat(axis, ca.SX.zeros(3, 1))
            else:
                unit_twist = ca.vertcat(ca.cross(origin, axis), axis)
            for name, coefficient in transform.argument.coefficients:
                if name in position:
                    columns[position[name]] = columns[position[name]] + coefficient * unit_twist
            prefix = ca.mtimes(prefix, elementary_of(transform))
        block = ca.horzcat(*columns)
        return block[3:6, :] if kind == "frame" else block

    @staticmethod
    def _output_rows(ca: Any, kind: str, chains: Sequence[str], transform_of: Any,
                     toleranced: Any) -> Any:
        """Rows of a point, line or distance output, by automatic differentiation."""
        first = transform_of(chains[0])[0:3, 3]
        if kind == "point":
            return ca.jacobian(first, toleranced)
        difference = transform_of(chains[1])[0:3, 3] - first
        length = ca.norm_2(difference)
        if kind == "line":
            return ca.jacobian(difference / length, toleranced)
        return ca.jacobian(length, toleranced)

    # ------------------------------------------------------------------ evaluation

    @property
    def n_rows(self) -> int:
        return len(self.rows)

    @property
    def n_toleranced(self) -> int:
        return len(self.toleranced)

    def _evaluate(self, which: str, points: NDArray[np.float64], width: int) -> NDArray:
        """A compiled function at many vectors (:class:`~tolalloc.compiled.MappedFunction`)."""
        function = self._functions[which]
        assert function.width == width
        return function.evaluate(points)

    def closure_function(self, x: Any) -> tuple[Any, Any]:
        """Closed loops: ``vec(J)`` and the loops' condition number at a solved vector ``x``
        (CasADi, for composing into other functions)."""
        assert self.closure is not None
        jacobian, condition = self._implicit_function(x)
        return jacobian, condition

    def solve(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Full parameter vectors with the loops closed (the vectors themselves for serial
        chains): the unknowns of :meth:`tolalloc.closure.Closure.solve` filled in. [mm, rad]"""
        if self.closure is None:
            return points
        return self.closure.solve(points)

    def conditions(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Condition number of the loops at each vector ``(N, n)`` (NaN for serial chains).

        The vectors are solved first; a singular pose is returned, not raised. [-]
        """
        points = np.atleast_2d(np.asarray(points, dtype=float))
        if self.closure is None:
            return np.full(points.shape[0], np.nan)
        return self._functions["closure"].evaluate_all(self.closure.solve(points))[1][:, 0]

    def jacobian(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Exact sensitivities at many parameter vectors.

        Parameters
        ----------
        points
            Full parameter vectors, shape (N, n_parameters). [mm, rad]

        Returns
        -------
        ndarray, shape (N, n_rows, n_toleranced)
            d(row)/d(toleranced parameter). [internal output unit per internal parameter unit]
        """
        width = self.n_rows * self.n_toleranced
        if self.closure is None:
            flat = self._evaluate("jacobian", points, width)
        else:
            flat = self._implicit_at(points)
        return flat.reshape(-1, self.n_toleranced, self.n_rows).transpose(0, 2, 1)

    def _implicit_at(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Closed loops: ``vec(J)`` at each row (loops solved), singular poses raised.

        One compiled pass from the predicted starts; the rows whose Newton steps did not
        converge there are solved in full (:meth:`tolalloc.closure.Closure.solve`) and
        evaluated again.
        """
        closure = self.closure
        assert closure is not None
        function = self._functions["closure"]
        solved = closure.starts(points)
        flat, conditions, scaled, unknowns = function.evaluate_all(solved)
        solved[:, list(closure.unknowns)] = unknowns
        hard = np.flatnonzero(~(scaled[:, 0] <= 1.0))
        if hard.size:
            solved[hard] = closure.solve(np.atleast_2d(points)[hard])
            flat[hard], conditions[hard] = function.evaluate_all(solved[hard])[:2]
        closure.check_conditions(solved, conditions[:, 0])
        return flat

    def chain_ends(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Homogeneous transforms of every output chain's end, shape (N, n_chains, 4, 4)."""
        flat = self._evaluate("kinematics", self.solve(points), 16 * len(self.chain_names))
        return flat.reshape(-1, len(self.chain_names), 4, 4).transpose(0, 1, 3, 2)

    @cached_property
    def row_dependencies(self) -> tuple[tuple[int, ...], ...]:
        """For each row, the positions (in ``motion``) of the motion variables it depends on.

        A component's worst case only varies with these, so the workspace search of a
        component runs over their sub-box (e.g. a point's sensitivities do not depend on the
        lead screws that merely translate it).
        """
        import casadi as ca

        # The loops' unknowns move with every workspace variable of the loops: a row that
        # varies with them varies with those variables, whatever its expression shows.
        looped: set[int] = set()
        if self.closure is not None:
            looped = {k for k, i in enumerate(self.motion)
                      if ca.depends_on(self.closure.residual, self._x[i])}
        out = []
        for r in range(self.n_rows):
            row = self._jacobian_sx[r, :]
            out.append(tuple(k for k, i in enumerate(self.motion)
                             if row.nnz() and (k in looped or ca.depends_on(row, self._x[i]))))
        return tuple(out)

    @cached_property
    def _column_structure(self) -> NDArray[np.bool_]:
        """(rows, toleranced): True where a sensitivity is not structurally zero."""
        sparsity = self._jacobian_sx.sparsity()
        structure = np.zeros((self.n_rows, self.n_toleranced), dtype=bool)
        rows, columns = sparsity.get_triplet()
        structure[np.asarray(rows, dtype=int), np.asarray(columns, dtype=int)] = True
        return structure

    def component_columns(self, component: Component) -> NDArray[np.intp]:
        """Toleranced parameters (column indices) that can affect a component at all."""
        return np.flatnonzero(self._column_structure[list(component.rows)].any(axis=0))

    def component_dependencies(self, component: Component) -> tuple[int, ...]:
        """Positions (in ``motion``) of the motion variables a component depends on."""
        found: set[int] = set()
        for r in component.rows:
            found.update(self.row_dependencies[r])
        return tuple(sorted(found))

    @cached_property
    def unit_scale(self) -> NDArray[np.float64]:
        """Factor turning the internal Jacobian into file units, shape (n_rows, n_toleranced).

        ``J_file = J_internal * unit_scale`` (output unit per parameter unit of the file).
        """
        row = np.array([self.units.factor(r.quantity) for r in self.rows])
        column = np.array([self.units.factor(self.parameter_quantities[i])
                           for i in self.toleranced])
        return column[None, :] / row[:, None]

    @property
    def toleranced_names(self) -> tuple[str, ...]:
        return tuple(self.parameter_names[i] for i in self.toleranced)

    @property
    def motion_names(self) -> tuple[str, ...]:
        return tuple(self.parameter_names[i] for i in self.motion)

    def component(self, output: str, name: str) -> Component:
        """The component ``name`` of ``output`` (a requirement's, say).

        Raises
        ------
        KeyError
            When the model has no such component.
        """
        for component in self.components:
            if component.output == output and component.name == name:
                return component
        raise KeyError((output, name))

    def block_function(self, rows: Sequence[int], columns: Sequence[int]) -> Any:
        """CasADi function ``x (n,) -> vec(J[rows, columns])`` (column-major, dense).

        Parameters
        ----------
        rows
            Error rows (positions in :attr:`rows`).
        columns
            Toleranced parameters (positions in :attr:`toleranced`).
        """
        import casadi as ca

        block = self._jacobian_sx[list(rows), list(columns)]
        return ca.Function("rows", [self._x], [ca.densify(ca.vec(block))])


@dataclass(frozen=True)
class WorkspaceBox:
    """The workspace: the box of the motion variables, every other parameter at its value.

    Attributes
    ----------
    lower, upper
        Corners of the box of the motion variables, shape ``(d,)``. [mm, rad]
    nominal
        Every parameter at its nominal value, shape ``(n,)``. [mm, rad]
    motion
        Positions of the motion variables in the parameter vector.
    """

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    nominal: NDArray[np.float64]
    motion: tuple[int, ...]

    @classmethod
    def of(cls, problem: Problem) -> WorkspaceBox:
        """The workspace of a problem."""
        ranges = [p.range for p in problem.motion_parameters if p.range is not None]
        return cls(
            lower=np.array([r[0] for r in ranges], dtype=float),
            upper=np.array([r[1] for r in ranges], dtype=float),
            nominal=np.array([p.value for p in problem.parameters], dtype=float),
            motion=tuple(i for i, p in enumerate(problem.parameters) if p.is_motion),
        )

    @property
    def nominal_pose(self) -> NDArray[np.float64]:
        """The motion variables at their nominal values, shape ``(d,)``. [mm, rad]"""
        return self.nominal[list(self.motion)]

    def fixing(self, positions: Sequence[int]) -> WorkspaceBox:
        """The box with the motion variables at ``positions`` (in :attr:`motion`) held at one
        value (their nominal one, moved into the range): for a component proven not to
        depend on them."""
        lower, upper, nominal = self.lower.copy(), self.upper.copy(), self.nominal.copy()
        for k in positions:
            value = float(np.clip(nominal[self.motion[k]], lower[k], upper[k]))
            lower[k] = upper[k] = nominal[self.motion[k]] = value
        return WorkspaceBox(lower=lower, upper=upper, nominal=nominal, motion=self.motion)

    @property
    def key(self) -> tuple[bytes, bytes, bytes]:
        """What results computed over this workspace depend on, for tables of kept results."""
        return (self.lower.tobytes(), self.upper.tobytes(), self.nominal.tobytes())

    def points(self, poses: NDArray[np.float64]) -> NDArray[np.float64]:
        """Full parameter vectors ``(N, n)`` of motion-variable poses ``(N, d)``."""
        poses = np.asarray(poses, dtype=float)
        count = poses.shape[0] if poses.ndim > 1 else 1
        points = np.repeat(self.nominal[None, :], count, axis=0)
        points[:, list(self.motion)] = poses.reshape(count, len(self.motion))
        return points


#: Error models kept for later problems of the same kinematics (a study's cases).
_MODELS: BoundedTable[tuple[Any, ...], ErrorModel] = BoundedTable(8)


def error_model(problem: Problem) -> ErrorModel:
    """The (cached) error model of a problem; problems with the same kinematics share one."""
    key = kinematics_key(problem)
    model = _MODELS.get(key)
    if model is None:
        model = ErrorModel(problem)
        _MODELS.put(key, model)
    if model.closure is not None:
        # Each problem's geometry and workspace get their solved lattice (poses start there).
        box = WorkspaceBox.of(problem)
        model.closure.register(box.nominal, box.lower, box.upper, problem.source)
    return model
