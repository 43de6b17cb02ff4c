"""Problem files: reading TOML and validating it into a :class:`Problem`.

This is the only module that reads TOML. :func:`read_toml` does the I/O; :func:`parse_problem`
validates already-parsed data (so tests can use inline TOML strings) and resolves every value
to tolalloc's internal units (mm, rad). Every mistake raises :class:`ProblemError` naming the
key path, what was found, what is expected and, for a misspelling, the nearest valid name.
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from . import catalogues
from .caps import MAX_GRID_POINTS, MAX_MAGNITUDE, MAX_MODEL_TRANSFORMS
from .chain import COMPOUND, ELEMENTARY, ChainTerm, Transform, expand_chains, parse_chain_terms
from .costs import CostModel, checked_cost, cost_model_from_mapping
from .errors import CatalogueError, ProblemError
from .fileformat import (
    DEVIATIONS,
    GRID_RANGE,
    HEADER,
    JOINT_ROLES,
    METHODS,
    OUTPUT_KINDS,
    PARAMETER,
    PROBLEM_FILE,
    PROCESS,
    REQUIREMENT,
    STARTS_RANGE,
    TOLERANCE_CLASSES,
    TOLERANCE_KINDS,
    WORKSPACE,
    Method,
)
from .files import read_input
from .loops import JointRole, Loop, check_loops, parse_loops
from .names import suggest
from .tolerances import Option, Process, ToleranceSpec
from .units import Units, parse_quantity

QuantityKind = Literal["length", "angle"]

VECTOR_COMPONENTS = {("point", "norm"), ("frame", "angle"), ("line", "angle")}
BUILTIN_PROBLEM = "femoral_neck.toml"


def component_quantity(output_kind: str, component: str) -> QuantityKind:
    """Whether a component of an output is a length or an angle."""
    if output_kind in ("point", "distance"):
        return "length"
    if output_kind == "twist":
        return "length" if component.startswith("d") else "angle"
    return "angle"


@dataclass(frozen=True)
class Parameter:
    """A symbol of the chains: nominal value, motion range and tolerance."""

    name: str
    value: float  #: Nominal value. [mm or rad]
    quantity: QuantityKind
    range: tuple[float, float] | None = None  #: Motion range; None for a fixed parameter.
    tolerance: ToleranceSpec | None = None  #: None for an exact parameter.
    joint: JointRole | None = None  #: Role in the loops (:mod:`tolalloc.loops`), if any.

    @property
    def is_motion(self) -> bool:
        return self.range is not None


@dataclass(frozen=True)
class Output:
    name: str
    kind: str
    chains: tuple[str, ...]

    @property
    def components(self) -> tuple[str, ...]:
        return OUTPUT_KINDS[self.kind][1]


@dataclass(frozen=True)
class Requirement:
    """One limited component; a file requirement without ``component`` gives several."""

    output: str
    component: str
    limit: float  #: Largest permitted error. [mm or rad]
    method: Method
    quantity: QuantityKind
    key: str  #: Key path in the file (``requirements[2]``).


@dataclass(frozen=True)
class Workspace:
    grid: int = 9  #: Samples per motion variable in the first pass.
    starts: int = 6  #: Best samples refined locally, per component.


@dataclass(frozen=True)
class Problem:
    """A validated problem; every value in internal units (mm, rad)."""

    name: str
    reference: str | None
    units: Units
    parameters: tuple[Parameter, ...]
    chains: Mapping[str, tuple[Transform, ...]]
    outputs: tuple[Output, ...]
    requirements: tuple[Requirement, ...]
    workspace: Workspace
    source: str = "<string>"
    data: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)
    #: What is valid but likely a mistake (a nominal value outside its range), one line each.
    warnings: tuple[str, ...] = field(default=(), compare=False)
    loops: tuple[Loop, ...] = ()  #: Loop closures; empty for serial chains.

    def parameter(self, name: str) -> Parameter:
        for parameter in self.parameters:
            if parameter.name == name:
                return parameter
        raise KeyError(name)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def motion_parameters(self) -> tuple[Parameter, ...]:
        return tuple(p for p in self.parameters if p.is_motion)

    @property
    def is_closed_loop(self) -> bool:
        """Whether the mechanism has loop closures (:mod:`tolalloc.loops`)."""
        return bool(self.loops)

    @property
    def toleranced_parameters(self) -> tuple[Parameter, ...]:
        return tuple(p for p in self.parameters if p.tolerance is not None)

    @property
    def tolerance_specs(self) -> tuple[ToleranceSpec, ...]:
        return tuple(p.tolerance for p in self.parameters if p.tolerance is not None)

    def output(self, name: str) -> Output:
        for output in self.outputs:
            if output.name == name:
                return output
        raise KeyError(name)

    def component_unit(self, output: str, component: str) -> str:
        """The file's unit of an output component (its length or its angle unit)."""
        return self.units.unit(component_quantity(self.output(output).kind, component))

    def to_file_units(self, value: float, quantity: QuantityKind) -> float:
        return self.units.from_internal(value, quantity)

    def file_ranges(self) -> dict[str, tuple[float, float]]:
        """The range of each motion variable, in the file's units."""
        return {p.name: (self.to_file_units(p.range[0], p.quantity),
                         self.to_file_units(p.range[1], p.quantity))
                for p in self.parameters if p.range is not None}

    def to_dict(self) -> dict[str, Any]:
        """The JSON document of ``tolalloc check``: the validated problem in the file's units."""
        units = self.units
        parameters = []
        for p in self.parameters:
            spec = p.tolerance
            entry: dict[str, Any] = {
                "name": p.name,
                "quantity": p.quantity,
                "value": units.from_internal(p.value, p.quantity),
                "range": None if p.range is None else [units.from_internal(v, p.quantity)
                                                       for v in p.range],
                "tolerance": None,
            }
            if p.joint is not None:
                entry["joint"] = p.joint
            if spec is not None:
                entry["tolerance"] = {
                    "class": spec.class_name,
                    "kind": spec.kind,
                    "baseline": None if spec.baseline is None else units.from_internal(
                        spec.baseline, p.quantity),
                    "baseline_choice": spec.baseline_choice,
                    "tightest": units.from_internal(spec.tightest, p.quantity),
                    "loosest": units.from_internal(spec.loosest, p.quantity),
                    "options": {o.name: units.from_internal(o.tolerance, p.quantity)
                                for o in spec.options} or None,
                }
            parameters.append(entry)
        return {
            "problem": self.name,
            "file": self.source,
            "units": {"length": units.length, "angle": units.angle},
            "parameters": parameters,
            "motion_variables": [p.name for p in self.motion_parameters],
            "chains": {name: " ".join(f"{t.kind}(...)" for t in ts)
                       for name, ts in self.chains.items()},
            "outputs": {o.name: {"kind": o.kind, "chains": list(o.chains),
                                 "components": list(o.components)} for o in self.outputs},
            "requirements": [
                {"output": r.output, "component": r.component, "method": r.method,
                 "limit": units.from_internal(r.limit, r.quantity)}
                for r in self.requirements
            ],
            "workspace": {"grid": self.workspace.grid, "starts": self.workspace.starts},
            "valid": True,
            "warnings": list(self.warnings),
        } | ({"loops": [{"name": loop.name, "kind": loop.kind, "chains": list(loop.chains),
                          "components": list(loop.components)} for loop in self.loops]}
             if self.loops else {})


# --------------------------------------------------------------------------- reading


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file (see :func:`tolalloc.files.read_input`: a regular UTF-8 file of at most
    :data:`tolalloc.caps.MAX_FILE_BYTES`); every failure is a :class:`ProblemError`."""
    return parse_toml_text(read_input(path), file=str(path))


def parse_toml_text(text: str, *, file: str = "<string>") -> dict[str, Any]:
    """Parse TOML text; a syntax error is a :class:`ProblemError` naming the line."""
    if text.startswith("\ufeff"):  # a byte-order mark is not TOML, but harmless
        text = text[1:]
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ProblemError(f"TOML syntax error: {error}", file=file) from None
    except RecursionError:
        raise ProblemError("arrays or inline tables nested too deeply to read", file=file,
                           expected="a problem file with at most a few levels of nesting"
                           ) from None


def builtin_problem_path() -> Path:
    """Path of the femoral-neck problem shipped inside the package."""
    return Path(str(resources.files("tolalloc") / "data" / BUILTIN_PROBLEM))


def load_problem(path: str | Path | None = None) -> Problem:
    """Read and validate a problem file (the built-in femoral-neck problem when None)."""
    path = builtin_problem_path() if path is None else Path(path)
    data = read_toml(path)
    return parse_problem(data, source=str(path))


def loads_problem(text: str, *, source: str = "<string>") -> Problem:
    """Validate a problem given as TOML text."""
    return parse_problem(parse_toml_text(text, file=source), source=source)


# --------------------------------------------------------------------------- helpers


def _unknown_keys(table: Mapping[str, Any], allowed: Sequence[str], key: str) -> None:
    for name in table:
        if name not in allowed:
            raise ProblemError(
                "unknown key",
                key=f"{key}.{name}" if key else str(name),
                found=name,
                expected="one of " + ", ".join(allowed),
                suggestion=suggest(name, allowed),
            )


def _table(value: Any, key: str, *, what: str = "a table") -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ProblemError(f"must be {what}", key=key, found=value, expected=what)
    return value


def _string(value: Any, key: str) -> str:
    if not isinstance(value, str):
        raise ProblemError("must be a string", key=key, found=value, expected="a string")
    return value


def _number(value: Any, key: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ProblemError("must be a finite number", key=key, found=value, expected="a number")
    if abs(value) > MAX_MAGNITUDE:
        raise ProblemError("too large: the sums would overflow", key=key, found=value,
                           expected=f"a number of at most {MAX_MAGNITUDE:.0e}")
    if positive and value <= 0:
        raise ProblemError("must be positive", key=key, found=value, expected="a number > 0")
    return float(value)


def _internal(raw: Any, kind: QuantityKind, units: Units, key: str) -> float:
    return parse_quantity(raw, key=key).to_internal(kind, units, key=key)


def _length_mm(raw: Any, units: Units, key: str, *, positive: bool = True) -> float:
    value = _internal(raw, "length", units, key)
    if positive and value <= 0:
        raise ProblemError("must be positive", key=key, found=raw, expected="a size > 0")
    return value


# --------------------------------------------------------------------------- parsing

# The keys of each table, from the declarations that the schema is made of (tolalloc.fileformat).
TOP_KEYS = PROBLEM_FILE.names
PARAMETER_KEYS = PARAMETER.names


def parse_problem(data: Mapping[str, Any], *, source: str = "<string>") -> Problem:
    """Validate parsed TOML data into a :class:`Problem` (errors carry ``source``)."""
    try:
        return _parse_problem(data, source)
    except ProblemError as error:
        raise error.located(file=source) from None


def _parse_problem(data: Mapping[str, Any], source: str) -> Problem:
    _unknown_keys(data, TOP_KEYS, "")
    name, reference = _parse_header(data, source)
    units = Units.from_mapping(_table(data.get("units", {}), "units"), key="units")
    raw_parameters = _table(data.get("parameters"), "parameters") if "parameters" in data else None
    if not raw_parameters:
        raise ProblemError("the problem has no parameters", key="parameters",
                           expected="a [parameters] table with the chains' symbols")
    # Chains first: they decide which parameters are lengths and which angles.
    chains = _parse_chains(data, raw_parameters)
    quantities = _parameter_quantities(chains, units, raw_parameters)
    parameters = _parse_parameters(raw_parameters, quantities,
                                   _table(data.get("tolerances", {}), "tolerances"), units)
    loops = _parse_loops(data, chains, parameters)
    outputs = _parse_outputs(data, chains)
    _check_model_size(chains, outputs, loops)
    return Problem(
        name=name,
        reference=reference,
        units=units,
        parameters=tuple(parameters),
        chains=chains,
        outputs=outputs,
        requirements=_parse_requirements(data, outputs, units),
        workspace=_parse_workspace(data, sum(p.is_motion for p in parameters)),
        source=source,
        data=copy.deepcopy(dict(data)),
        warnings=_range_warnings(parameters, units),
        loops=loops,
    )


def _parse_loops(data: Mapping[str, Any], chains: Mapping[str, tuple[Transform, ...]],
                 parameters: Sequence[Parameter]) -> tuple[Loop, ...]:
    """The ``[[loops]]`` and the joint roles, checked (:mod:`tolalloc.loops`)."""
    loops = parse_loops(data, chains)
    symbols = {name: {s for t in transforms for s in t.argument.names}
               for name, transforms in chains.items()}
    check_loops(loops, {p.name: p.joint for p in parameters if p.joint is not None},
                [p.name for p in parameters if p.is_motion],
                [p.name for p in parameters if p.tolerance is not None], symbols)
    return loops


def _check_model_size(chains: Mapping[str, tuple[Transform, ...]],
                      outputs: Sequence[Output], loops: Sequence[Loop] = ()) -> None:
    """The chains that the outputs (and the loops) use hold at most MAX_MODEL_TRANSFORMS
    transforms."""
    used = dict.fromkeys([*(name for output in outputs for name in output.chains),
                          *(name for loop in loops for name in loop.chains)])
    total = sum(len(chains[name]) for name in used)
    if total > MAX_MODEL_TRANSFORMS:
        raise ProblemError(
            f"the outputs use chains of {total} elementary transforms in all",
            key="outputs", expected=f"at most {MAX_MODEL_TRANSFORMS} transforms over the "
            "chains that the outputs use")


def _range_warnings(parameters: Sequence[Parameter], units: Units) -> tuple[str, ...]:
    """A warning for each motion variable whose nominal value lies outside its range."""
    warnings = []
    for p in parameters:
        if p.range is not None and not p.range[0] <= p.value <= p.range[1]:
            shown = [f"{units.from_internal(v, p.quantity):.6g}" for v in (p.value, *p.range)]
            warnings.append(
                f"[parameters.{p.name}.value] the nominal value {shown[0]} lies outside the "
                f"range [{shown[1]}, {shown[2]}]; the workspace is the range, the value is "
                "used only where the variable is held fixed (sensitivity, maps)")
    return tuple(warnings)


def _parse_header(data: Mapping[str, Any], source: str) -> tuple[str, str | None]:
    """The ``[problem]`` table: name (default: the file's stem) and reference."""
    header = _table(data.get("problem", {}), "problem")
    _unknown_keys(header, HEADER.names, "problem")
    name = _string(header.get("name", Path(source).stem), "problem.name")
    reference = header.get("reference")
    if reference is not None:
        reference = _string(reference, "problem.reference")
    if "description" in header:
        _string(header["description"], "problem.description")
    return name, reference


def _parse_chains(data: Mapping[str, Any], raw_parameters: Mapping[str, Any]
                  ) -> dict[str, tuple[Transform, ...]]:
    """Every chain of ``[chains]``, flattened into elementary transforms."""
    raw_chains = _table(data.get("chains"), "chains") if "chains" in data else None
    if not raw_chains:
        raise ProblemError("the problem has no chains", key="chains",
                           expected='a [chains] table such as E = "tz(la) ty(lb)"')
    terms: dict[str, list[ChainTerm]] = {}
    for chain_name, text in raw_chains.items():
        key = f"chains.{chain_name}"
        if isinstance(text, list):
            if not all(isinstance(t, str) for t in text):
                raise ProblemError("must be a string or an array of strings", key=key, found=text)
            text = " ".join(text)
        text = _string(text, key)
        if chain_name in raw_parameters:
            raise ProblemError("a chain and a parameter share this name", key=key,
                               found=chain_name, expected="distinct names")
        if chain_name in COMPOUND or chain_name in ELEMENTARY:
            raise ProblemError("a chain may not be named like a transform", key=key,
                               found=chain_name)
        terms[chain_name] = parse_chain_terms(text, key=key)
    return expand_chains(terms)


def _parameter_quantities(chains: Mapping[str, tuple[Transform, ...]], units: Units,
                          raw_parameters: Mapping[str, Any]) -> dict[str, QuantityKind]:
    """Whether each parameter is a length or an angle, by the transforms that use it."""
    quantities: dict[str, QuantityKind] = {}
    first_use: dict[str, str] = {}
    for transforms in chains.values():
        for transform in transforms:
            # A constant with a unit of the wrong kind (tx(30 deg)) is caught here, with its key.
            transform.argument.constant(transform.quantity, units, key=transform.key)
            for symbol in transform.argument.names:
                if symbol not in raw_parameters:
                    raise ProblemError(
                        f"unknown parameter {symbol!r}",
                        key=transform.key,
                        found=symbol,
                        expected="a name defined in [parameters]",
                        suggestion=suggest(symbol, list(raw_parameters)),
                    )
                previous = quantities.get(symbol)
                if previous is not None and previous != transform.quantity:
                    raise ProblemError(
                        f"parameter {symbol!r} is used as {_ARTICLE[previous]} (in "
                        f"{first_use[symbol]}) and as {_ARTICLE[transform.quantity]} "
                        f"({transform.kind} in {transform.key})",
                        key=f"parameters.{symbol}",
                        expected="each parameter used either as a length or as an angle",
                    )
                quantities[symbol] = transform.quantity
                first_use.setdefault(symbol, transform.key)
    return quantities


_ARTICLE = {"length": "a length", "angle": "an angle"}


def _parse_parameters(raw_parameters: Mapping[str, Any], quantities: Mapping[str, QuantityKind],
                      raw_tolerances: Mapping[str, Any], units: Units) -> list[Parameter]:
    """Every parameter, used by some chain, with its tolerance resolved."""
    parameters: list[Parameter] = []
    for parameter_name, raw in raw_parameters.items():
        key = f"parameters.{parameter_name}"
        if parameter_name not in quantities:
            raise ProblemError(
                f"parameter {parameter_name!r} is not used by any chain",
                key=key,
                expected="every parameter used in [chains] (remove it, or use it)",
            )
        parameters.append(
            _parse_parameter(parameter_name, raw, quantities[parameter_name], raw_tolerances,
                             units, key)
        )
    used_classes = {
        p.tolerance.class_name for p in parameters if p.tolerance and p.tolerance.class_name
    }
    for class_name in raw_tolerances:
        if class_name not in used_classes:
            # An unused class is most likely a misspelt reference; still validate its shape.
            _table(raw_tolerances[class_name], f"tolerances.{class_name}")
    return parameters


def _parse_parameter(
    name: str,
    raw: Any,
    quantity: QuantityKind,
    raw_tolerances: Mapping[str, Any],
    units: Units,
    key: str,
) -> Parameter:
    if not isinstance(raw, Mapping):
        # A bare value is a shorthand for { value = ... }.
        raw = {"value": raw}
    _unknown_keys(raw, PARAMETER_KEYS, key)
    if "value" not in raw:
        raise ProblemError("a parameter needs a value", key=f"{key}.value",
                           expected="a nominal value such as value = 100")
    value = _internal(raw["value"], quantity, units, f"{key}.value")
    motion_range = _parse_range(raw["range"], quantity, units, key) if "range" in raw else None
    weight = _number(raw.get("weight", 1.0), f"{key}.weight")
    if weight < 0:
        raise ProblemError("must not be negative", key=f"{key}.weight", found=raw["weight"],
                           expected="a weight >= 0")
    size = _length_mm(raw["size"], units, f"{key}.size") if "size" in raw else None
    span = _length_mm(raw["span"], units, f"{key}.span") if "span" in raw else None
    tolerance: ToleranceSpec | None = None
    if "tolerance" in raw:
        if raw.get("size") is None and quantity == "length":
            size = abs(value)
        tolerance = _parse_tolerance(name, raw["tolerance"], quantity, raw_tolerances, units,
                                     weight, size, span, key)
    elif "span" in raw:
        raise ProblemError("'span' is only meaningful with an iso492 tolerance",
                           key=f"{key}.span", expected="a tolerance = \"CLASS\" of kind iso492")
    joint = raw.get("joint")
    if joint is not None and joint not in JOINT_ROLES:
        raise ProblemError("unknown joint role", key=f"{key}.joint", found=joint,
                           expected='"actuated" or "passive"',
                           suggestion=suggest(str(joint), JOINT_ROLES))
    return Parameter(name=name, value=value, quantity=quantity, range=motion_range,
                     tolerance=tolerance, joint=joint)


def _parse_range(bounds: Any, quantity: QuantityKind, units: Units,
                 key: str) -> tuple[float, float]:
    """A motion range ``[min, max]``, min below max. [mm or rad]"""
    if not isinstance(bounds, list) or len(bounds) != 2:
        raise ProblemError("must be [min, max]", key=f"{key}.range", found=bounds,
                           expected="an array of two values [min, max]")
    low = _internal(bounds[0], quantity, units, f"{key}.range[0]")
    high = _internal(bounds[1], quantity, units, f"{key}.range[1]")
    if not low < high:
        raise ProblemError("the range's min must be below its max", key=f"{key}.range",
                           found=bounds, expected="[min, max] with min < max")
    return low, high


def _parse_tolerance(name: str, reference: Any, quantity: QuantityKind,
                     raw_tolerances: Mapping[str, Any], units: Units, weight: float,
                     size: float | None, span: float | None, key: str) -> ToleranceSpec:
    """A parameter's ``tolerance``: a fixed value, or the name of a tolerance class."""
    tkey = f"{key}.tolerance"
    class_name: str | None = None
    if isinstance(reference, str):
        try:
            fixed = parse_quantity(reference, key=tkey)
        except ProblemError:
            class_name = reference
    else:
        fixed = parse_quantity(reference, key=tkey)
    if class_name is None:
        tolerance_value = fixed.to_internal(quantity, units, key=tkey)
        if tolerance_value < 0:
            raise ProblemError("a tolerance must not be negative", key=tkey,
                               found=reference, expected="a tolerance >= 0")
        return ToleranceSpec(parameter=name, kind="fixed", quantity=quantity,
                             baseline=tolerance_value, baseline_cost=0.0, weight=weight)
    if class_name not in raw_tolerances:
        raise ProblemError(
            f"unknown tolerance class {class_name!r}",
            key=tkey,
            found=class_name,
            expected="a [tolerances.NAME] table, or a fixed tolerance such as \"0.01 mm\"",
            suggestion=suggest(class_name, list(raw_tolerances)),
        )
    return _parse_tolerance_class(name, quantity, class_name, raw_tolerances[class_name], units,
                                  weight, size=size, span=span, parameter_key=key)


CLASS_KEYS: dict[str, tuple[str, ...]] = {kind: TOLERANCE_CLASSES.keys(kind)
                                          for kind in TOLERANCE_KINDS}
PROCESS_KEYS = PROCESS.names


def _parse_tolerance_class(
    parameter: str,
    quantity: QuantityKind,
    class_name: str,
    raw: Any,
    units: Units,
    weight: float,
    *,
    size: float | None,
    span: float | None,
    parameter_key: str,
) -> ToleranceSpec:
    key = f"tolerances.{class_name}"
    table = _table(raw, key)
    kind = table.get("kind")
    if kind not in TOLERANCE_KINDS:
        raise ProblemError(
            "unknown tolerance kind",
            key=f"{key}.kind",
            found=kind,
            expected="one of " + ", ".join(TOLERANCE_KINDS),
            suggestion=suggest(str(kind), TOLERANCE_KINDS),
        )
    _unknown_keys(table, CLASS_KEYS[kind], key)
    common = {"parameter": parameter, "kind": kind, "quantity": quantity,
              "class_name": class_name, "weight": weight}
    if kind in ("iso286", "iso492", "options"):
        options = _discrete_options(kind, quantity, table, units, key, size=size, span=span,
                                    parameter_key=parameter_key)
        names = [o[0] for o in options]
        costs = _discrete_costs(table.get("cost"), names, options, key, kind, units, quantity)
        built = sorted(
            (Option(n, t, c * weight) for (n, t), c in zip(options, costs, strict=True)),
            key=lambda o: (o.tolerance, o.cost),
        )
        spec = ToleranceSpec(**common, options=tuple(built),
                             size=size if kind != "options" else None)
        return _with_baseline(spec, table, units, key, names)
    if kind == "continuous":
        return _with_baseline(_continuous_spec(table, common, units, key), table, units, key,
                              [])
    processes = _parse_processes(table, quantity, units, weight, key)
    spec = ToleranceSpec(**common, processes=tuple(processes))
    return _with_baseline(spec, table, units, key, [p.name for p in processes])


def _continuous_spec(table: Mapping[str, Any], common: dict[str, Any], units: Units,
                     key: str) -> ToleranceSpec:
    """A continuous class: any tolerance in ``[min, max]``, costed by a model."""
    quantity = common["quantity"]
    for bound in ("min", "max"):
        if bound not in table:
            raise ProblemError(f"a continuous class needs {bound!r}", key=f"{key}.{bound}",
                               expected="a tolerance value")
    lower = _internal(table["min"], quantity, units, f"{key}.min")
    upper = _internal(table["max"], quantity, units, f"{key}.max")
    if lower <= 0:
        raise ProblemError("the tightest tolerance must be positive", key=f"{key}.min",
                           found=table["min"], expected="min > 0")
    if not lower < upper:
        raise ProblemError("min must be below max", key=f"{key}.max", found=table["max"],
                           expected="max > min")
    model = _model_cost(table.get("cost"), f"{key}.cost", units, quantity).scaled(
        common["weight"])
    _cost_at(model, lower, f"{key}.cost", units, quantity)
    return ToleranceSpec(**common, lower=lower, upper=upper, cost_model=model)


def _parse_processes(table: Mapping[str, Any], quantity: QuantityKind, units: Units,
                     weight: float, key: str) -> list[Process]:
    """The ``[[tolerances.CLASS.process]]`` array of a processes class."""
    raw_processes = table.get("process")
    if not isinstance(raw_processes, list) or not raw_processes:
        raise ProblemError(
            "a processes class needs at least one [[tolerances.CLASS.process]]",
            key=f"{key}.process",
            found=raw_processes,
            expected="an array of tables with name, min, max and cost",
        )
    processes: list[Process] = []
    for index, raw_process in enumerate(raw_processes):
        pkey = f"{key}.process[{index}]"
        process = _table(raw_process, pkey)
        _unknown_keys(process, PROCESS_KEYS, pkey)
        for needed in PROCESS.required:
            if needed not in process:
                raise ProblemError(f"a process needs {needed!r}", key=f"{pkey}.{needed}",
                                   expected="name, min, max and cost")
        process_name = _string(process["name"], f"{pkey}.name")
        if any(p.name == process_name for p in processes):
            raise ProblemError("duplicate process name", key=f"{pkey}.name", found=process_name)
        lower = _internal(process["min"], quantity, units, f"{pkey}.min")
        upper = _internal(process["max"], quantity, units, f"{pkey}.max")
        if lower <= 0 or not lower <= upper:
            raise ProblemError("a process range needs 0 < min <= max", key=f"{pkey}.min",
                               found=[process["min"], process["max"]],
                               expected="0 < min <= max")
        model = _model_cost(process["cost"], f"{pkey}.cost", units, quantity).scaled(weight)
        _cost_at(model, lower, f"{pkey}.cost", units, quantity)
        processes.append(Process(process_name, lower, upper, model))
    return processes


def _discrete_options(
    kind: str,
    quantity: QuantityKind,
    table: Mapping[str, Any],
    units: Units,
    key: str,
    *,
    size: float | None,
    span: float | None,
    parameter_key: str,
) -> list[tuple[str, float]]:
    """(name, tolerance [internal]) of every option of a discrete class."""
    if kind == "iso286":
        return _iso286_options(quantity, table, key, size, parameter_key)
    if kind == "iso492":
        return _iso492_options(quantity, table, units, key, size, span, parameter_key)
    return _named_options(quantity, table, units, key)


def _iso286_options(quantity: QuantityKind, table: Mapping[str, Any], key: str,
                    size: float | None, parameter_key: str) -> list[tuple[str, float]]:
    """The IT grades of an iso286 class at the parameter's size. [mm]"""
    if quantity != "length":
        raise ProblemError(
            "iso286 grades tolerance lengths, but this parameter is an angle",
            key=f"{parameter_key}.tolerance", expected="an iso492, options or continuous "
            "class for an angle")
    grades = table.get("grades")
    if grades is None:
        cost = table.get("cost")
        grades = list(cost) if isinstance(cost, Mapping) and "model" not in cost else None
    if not isinstance(grades, list) or not grades:
        raise ProblemError("an iso286 class needs its grades", key=f"{key}.grades",
                           found=grades, expected='an array such as ["IT5", "IT6", "IT7"]')
    deviation = table.get("deviation", DEVIATIONS[0])
    if deviation not in DEVIATIONS:
        raise ProblemError("unknown deviation", key=f"{key}.deviation", found=deviation,
                           expected='"band" or "half"',
                           suggestion=suggest(str(deviation), DEVIATIONS))
    factor = 1.0 if deviation == "band" else 0.5
    assert size is not None
    options: list[tuple[str, float]] = []
    for index, grade in enumerate(grades):
        gkey = f"{key}.grades[{index}]"
        grade = _string(grade, gkey)
        canonical = grade.strip().upper()
        try:
            micrometres = catalogues.iso286_tolerance(grade, size)
        except CatalogueError as error:
            # A grade ISO 286 lacks is the grade's fault; otherwise the size's.
            where = gkey if canonical not in catalogues.ISO286_GRADES else (
                f"{parameter_key}.size")
            raise CatalogueError(error.message, key=where, found=error.found,
                                 expected=error.expected,
                                 suggestion=error.suggestion) from None
        if any(name == canonical for name, _ in options):
            raise ProblemError("duplicate grade", key=gkey, found=grade)
        options.append((canonical, micrometres * 1e-3 * factor))
    return options


def _iso492_options(quantity: QuantityKind, table: Mapping[str, Any], units: Units, key: str,
                    size: float | None, span: float | None,
                    parameter_key: str) -> list[tuple[str, float]]:
    """The bearing classes of an iso492 class: runout Kia over the span. [rad]"""
    if quantity != "angle":
        raise ProblemError(
            "iso492 bearing classes tolerance joint angles, but this parameter is a length",
            key=f"{parameter_key}.tolerance", expected="an iso286, options or continuous "
            "class for a length")
    classes = table.get("classes", list(catalogues.BEARING_CLASSES))
    if not isinstance(classes, list) or not classes:
        raise ProblemError("must be an array of bearing classes", key=f"{key}.classes",
                           found=classes, expected='e.g. ["normal", "6", "5", "4", "2"]')
    bore = size if size is not None else (
        _length_mm(table["size"], units, f"{key}.size") if "size" in table else None)
    if bore is None:
        raise ProblemError("an iso492 class needs the bearing bore size", key=f"{key}.size",
                           expected="size = BORE (mm) in the class or the parameter")
    bearing_span = span if span is not None else (
        _length_mm(table["span"], units, f"{key}.span") if "span" in table else None)
    if bearing_span is None:
        raise ProblemError("an iso492 class needs the span between the bearings",
                           key=f"{key}.span",
                           expected="span = DISTANCE (mm) in the class or the parameter")
    options: list[tuple[str, float]] = []
    for index, raw_class in enumerate(classes):
        ckey = f"{key}.classes[{index}]"
        try:
            canonical = catalogues.bearing_class(raw_class)
        except ProblemError as error:
            raise CatalogueError(error.message, key=ckey, found=error.found,
                                 expected=error.expected,
                                 suggestion=error.suggestion) from None
        try:
            ring = catalogues.iso492_inner_ring(canonical, bore)
        except CatalogueError as error:
            # Named where the bore was set: the parameter's own size, else the class's.
            where = f"{parameter_key}.size" if size is not None else f"{key}.size"
            raise CatalogueError(error.message, key=where, found=error.found,
                                 expected=error.expected) from None
        if any(name == canonical for name, _ in options):
            raise ProblemError("duplicate bearing class", key=ckey, found=raw_class)
        # Angular tolerance of a shaft in two bearings: runout over the span. [rad]
        options.append((canonical, ring.radial_runout * 1e-3 / bearing_span))
    return options


def _named_options(quantity: QuantityKind, table: Mapping[str, Any], units: Units,
                   key: str) -> list[tuple[str, float]]:
    """The ``options = { NAME = tolerance }`` of an options class. [mm or rad]"""
    raw_options = _table(table.get("options"), f"{key}.options",
                         what="a table { NAME = tolerance, ... }")
    if not raw_options:
        raise ProblemError("an options class needs options", key=f"{key}.options",
                           expected="a table { NAME = tolerance, ... }")
    options = []
    for option_name, raw_value in raw_options.items():
        okey = f"{key}.options.{option_name}"
        tolerance = _internal(raw_value, quantity, units, okey)
        if tolerance < 0:
            raise ProblemError("a tolerance must not be negative", key=okey, found=raw_value,
                               expected="a tolerance >= 0")
        options.append((str(option_name), tolerance))
    return options


def _canonical_option(kind: str, name: Any, names: Sequence[str]) -> str | None:
    if kind == "iso492":
        try:
            return catalogues.bearing_class(name)
        except ProblemError:
            return None
    if kind == "iso286" and isinstance(name, str):
        return name.strip().upper()
    return str(name)


def _discrete_costs(
    raw: Any,
    names: Sequence[str],
    options: Sequence[tuple[str, float]],
    key: str,
    kind: str,
    units: Units,
    quantity: QuantityKind,
) -> list[float]:
    ckey = f"{key}.cost"
    if raw is None:
        raise ProblemError("a tolerance class needs a cost", key=ckey,
                           expected="a table { OPTION = cost, ... } or a cost model")
    table = _table(raw, ckey, what="a table { OPTION = cost, ... } or { model = ... }")
    if "model" in table:
        model = _model_cost(table, ckey, units, quantity)
        # A zero tolerance costs infinitely much: the option is never chosen.
        return [_cost_at(model, t, ckey, units, quantity) if t > 0 else math.inf
                for _, t in options]
    by_name: dict[str, float] = {}
    for raw_name, raw_cost in table.items():
        canonical = _canonical_option(kind, raw_name, names)
        if canonical not in names:
            raise ProblemError(
                "cost given for an option that the class does not offer",
                key=f"{ckey}.{raw_name}",
                found=raw_name,
                expected="one of " + ", ".join(names),
                suggestion=suggest(str(raw_name), names),
            )
        value = _number(raw_cost, f"{ckey}.{raw_name}")
        if value < 0:
            raise ProblemError("a cost must not be negative", key=f"{ckey}.{raw_name}",
                               found=raw_cost, expected="a cost >= 0")
        by_name[str(canonical)] = value
    missing = [n for n in names if n not in by_name]
    if missing:
        raise ProblemError(f"no cost for option {missing[0]!r}", key=ckey,
                           expected="a cost for every option: " + ", ".join(names))
    return [by_name[n] for n in names]


def _cost_at(model: CostModel, tolerance: float, key: str, units: Units,
             quantity: QuantityKind) -> float:
    """A cost model's cost at a tolerance [mm or rad]; an overflow is the model's error."""
    cost = checked_cost(model, tolerance)
    if cost is None:
        shown = f"{units.from_internal(tolerance, quantity):.6g} {units.unit(quantity)}"
        raise ProblemError(f"the cost model overflows at the tolerance {shown}", key=key,
                           expected=f"a model whose cost stays at most {MAX_MAGNITUDE:.0e} "
                           "over the class's tolerances")
    return cost


def _model_cost(raw: Any, key: str, units: Units, quantity: QuantityKind) -> CostModel:
    table = _table(raw, key, what="a cost model such as { model = \"reciprocal\", a = 0, b = 1 }")
    # The model is written for tolerances in the file's unit; convert it to internal units.
    model = cost_model_from_mapping(table, key=key)
    converted = model.in_unit(units.factor(quantity))
    if not math.isfinite(converted.b) or (model.b > 0) != (converted.b > 0):
        # b * factor**k under- or overflows: the model would cost nothing or everything
        internal = "millimetres" if quantity == "length" else "radians"
        flow = "underflows" if converted.b == 0 else "overflows"
        raise ProblemError(f"the cost model cannot be converted to {internal} (b times the "
                           f"unit's factor to the power k {flow})", key=key,
                           expected="a smaller exponent k")
    return converted


def _with_baseline(
    spec: ToleranceSpec, table: Mapping[str, Any], units: Units, key: str, names: Sequence[str]
) -> ToleranceSpec:
    from dataclasses import replace

    if "baseline" not in table:
        return spec
    raw = table["baseline"]
    bkey = f"{key}.baseline"
    if spec.is_discrete:
        option_names = [o.name for o in spec.options]
        canonical = _canonical_option(spec.kind, raw, option_names) if isinstance(
            raw, str | int) and not isinstance(raw, bool) else None
        if canonical in option_names and not (
            spec.kind == "options" and not isinstance(raw, str)
        ):
            option = next(o for o in spec.options if o.name == canonical)
            return replace(spec, baseline=option.tolerance, baseline_choice=option.name,
                           baseline_cost=option.cost)
        if isinstance(raw, str):
            try:
                quantity_value = parse_quantity(raw, key=bkey)
            except ProblemError:
                raise ProblemError(
                    "unknown baseline option",
                    key=bkey,
                    found=raw,
                    expected="one of " + ", ".join(option_names) + " or a tolerance value",
                    suggestion=suggest(raw, option_names),
                ) from None
            value = quantity_value.to_internal(spec.quantity, units, key=bkey)
        else:
            value = _internal(raw, spec.quantity, units, bkey)
        if value <= 0:
            raise ProblemError("a baseline tolerance must be positive", key=bkey, found=raw,
                               expected="a tolerance > 0")
        # A value between options is costed as the cheapest option at least as tight.
        tight = [o for o in spec.options if o.tolerance <= value * (1 + 1e-9)]
        choice = min(tight, key=lambda o: o.cost) if tight else None
        return replace(spec, baseline=value, baseline_choice=None,
                       baseline_cost=choice.cost if choice else None)
    if spec.kind == "processes" and isinstance(raw, str) and raw in names:
        process = next(p for p in spec.processes if p.name == raw)
        return replace(spec, baseline=process.upper, baseline_choice=process.name,
                       baseline_cost=float(process.cost.cost(process.upper)))
    try:
        value = _internal(raw, spec.quantity, units, bkey)
    except ProblemError as error:
        if spec.kind == "processes" and isinstance(raw, str):
            raise ProblemError("unknown baseline process", key=bkey, found=raw,
                               expected="a process name or a tolerance value",
                               suggestion=suggest(raw, names)) from None
        raise error
    if value <= 0:
        raise ProblemError("a baseline tolerance must be positive", key=bkey, found=raw,
                           expected="a tolerance > 0")
    if spec.kind == "continuous":
        assert spec.lower is not None and spec.upper is not None
        if not spec.lower * (1 - 1e-12) <= value <= spec.upper * (1 + 1e-12):
            raise ProblemError("the baseline lies outside [min, max]", key=bkey, found=raw,
                               expected="min <= baseline <= max")
        return replace(spec, baseline=value, baseline_cost=spec.cost_of(value))
    holding = [p for p in spec.processes if p.lower * (1 - 1e-12) <= value <= p.upper * (1 + 1e-12)]
    if not holding:
        raise ProblemError("no process holds the baseline tolerance", key=bkey, found=raw,
                           expected="a tolerance inside one process's [min, max]")
    best = min(holding, key=lambda p: float(p.cost.cost(value)))
    return replace(spec, baseline=value, baseline_choice=best.name,
                   baseline_cost=float(best.cost.cost(value)))


def _parse_outputs(data: Mapping[str, Any], chains: Mapping[str, Any]) -> tuple[Output, ...]:
    raw_outputs = _table(data.get("outputs", {}), "outputs")
    if not raw_outputs:
        raise ProblemError("the problem has no outputs", key="outputs",
                           expected='an [outputs] table such as tip = { point = "E" }')
    outputs = []
    for output_name, raw in raw_outputs.items():
        key = f"outputs.{output_name}"
        table = _table(raw, key, what='a table such as { point = "CHAIN" }')
        kinds = [k for k in table]
        if len(kinds) != 1 or kinds[0] not in OUTPUT_KINDS:
            bad = next((k for k in kinds if k not in OUTPUT_KINDS), kinds[-1] if kinds else None)
            raise ProblemError(
                "an output is exactly one of " + ", ".join(OUTPUT_KINDS),
                key=f"{key}.{bad}" if bad else key,
                found=bad if bad else table,
                expected='e.g. { point = "CHAIN" } or { line = ["A", "B"] }',
                suggestion=suggest(str(bad), list(OUTPUT_KINDS)) if bad else None,
            )
        kind = kinds[0]
        count = OUTPUT_KINDS[kind][0]
        value = table[kind]
        names = [value] if isinstance(value, str) else value
        if not isinstance(names, list) or len(names) != count or not all(
            isinstance(n, str) for n in names
        ):
            raise ProblemError(
                f"a {kind} output takes {count} chain name(s)",
                key=f"{key}.{kind}",
                found=value,
                expected='"CHAIN"' if count == 1 else '["CHAIN_A", "CHAIN_B"]',
            )
        for chain_name in names:
            if chain_name not in chains:
                raise ProblemError(
                    f"unknown chain {chain_name!r}",
                    key=f"{key}.{kind}",
                    found=chain_name,
                    expected="a chain defined in [chains]",
                    suggestion=suggest(chain_name, list(chains)),
                )
        if count == 2 and names[0] == names[1]:
            raise ProblemError(f"a {kind} needs two different chains", key=f"{key}.{kind}",
                               found=value)
        outputs.append(Output(str(output_name), kind, tuple(names)))
    return tuple(outputs)


def _parse_requirements(
    data: Mapping[str, Any], outputs: Sequence[Output], units: Units
) -> tuple[Requirement, ...]:
    raw = data.get("requirements", [])
    if not isinstance(raw, list):
        raise ProblemError("must be an array of tables ([[requirements]])", key="requirements",
                           found=raw)
    by_name = {o.name: o for o in outputs}
    requirements: list[Requirement] = []
    seen: set[tuple[str, str, str]] = set()
    for index, item in enumerate(raw):
        key = f"requirements[{index}]"
        table = _table(item, key)
        _unknown_keys(table, REQUIREMENT.names, key)
        if "output" not in table:
            raise ProblemError("a requirement needs an output", key=f"{key}.output",
                               expected="the name of an output")
        output_name = _string(table["output"], f"{key}.output")
        if output_name not in by_name:
            raise ProblemError(
                f"unknown output {output_name!r}",
                key=f"{key}.output",
                found=output_name,
                expected="an output defined in [outputs]",
                suggestion=suggest(output_name, list(by_name)),
            )
        output = by_name[output_name]
        if "component" in table:
            component = _string(table["component"], f"{key}.component")
            if component not in output.components:
                raise ProblemError(
                    f"output {output_name!r} ({output.kind}) has no component {component!r}",
                    key=f"{key}.component",
                    found=component,
                    expected="one of " + ", ".join(output.components),
                    suggestion=suggest(component, output.components),
                )
            components: tuple[str, ...] = (component,)
        else:
            components = output.components
        method = table.get("method", "worst-case")
        if method not in METHODS:
            raise ProblemError("unknown method", key=f"{key}.method", found=method,
                               expected='"worst-case" or "rss"',
                               suggestion=suggest(str(method), METHODS))
        if "limit" not in table:
            raise ProblemError("a requirement needs a limit", key=f"{key}.limit",
                               expected="the largest permitted error")
        quantities = {component_quantity(output.kind, c) for c in components}
        limit_quantity = parse_quantity(table["limit"], key=f"{key}.limit")
        if len(quantities) > 1 and limit_quantity.unit is not None:
            raise ProblemError(
                f"the components of {output_name!r} mix lengths and angles, so the limit "
                "cannot carry one unit",
                key=f"{key}.limit",
                found=table["limit"],
                expected="a bare number (in the file's units) or one requirement per component",
            )
        for component in components:
            quantity = component_quantity(output.kind, component)
            limit = limit_quantity.to_internal(quantity, units, key=f"{key}.limit")
            if limit <= 0:
                raise ProblemError("a limit must be positive", key=f"{key}.limit",
                                   found=table["limit"], expected="a limit > 0")
            identity = (output_name, component, method)
            if identity in seen:
                raise ProblemError(
                    f"{output_name}.{component} ({method}) is limited twice",
                    key=key,
                    expected="one requirement per output component and method",
                )
            seen.add(identity)
            requirements.append(
                Requirement(output_name, component, limit, method, quantity, key)
            )
    return tuple(requirements)


def _parse_workspace(data: Mapping[str, Any], motion: int) -> Workspace:
    """The ``[workspace]`` table; its grid over ``motion`` variables within MAX_GRID_POINTS."""
    table = _table(data.get("workspace", {}), "workspace")
    _unknown_keys(table, WORKSPACE.names, "workspace")
    values = {}
    for name, (minimum, maximum) in (("grid", GRID_RANGE), ("starts", STARTS_RANGE)):
        if name in table:
            raw = table[name]
            if isinstance(raw, bool) or not isinstance(raw, int) or not minimum <= raw <= maximum:
                raise ProblemError("must be a whole number in range", key=f"workspace.{name}",
                                   found=raw, expected=f"an integer from {minimum} to {maximum}")
            values[name] = raw
    workspace = Workspace(**values)
    if workspace.grid ** motion > MAX_GRID_POINTS:
        largest = max(2, int(MAX_GRID_POINTS ** (1 / motion) + 1e-9))
        raise ProblemError(
            f"a grid of {workspace.grid} per variable over {motion} motion variables is "
            f"{workspace.grid ** motion:.3g} points, more than the {MAX_GRID_POINTS:.0e} that "
            "the search evaluates", key="workspace.grid", found=workspace.grid,
            expected=f"grid <= {largest} for {motion} motion variables")
    return workspace


# --------------------------------------------------------------------------- editing


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """Set a value addressed by a study's dotted key (requirements by output name).

    ``requirements.OUTPUT[.COMPONENT].limit`` addresses the requirement(s) of that output (and
    component); every other key is a plain path of tables. A key that addresses nothing is a
    :class:`ProblemError`.
    """
    parts = key.split(".")
    if parts[0] == "requirements":
        if len(parts) not in (3, 4):
            raise ProblemError("a requirement key is requirements.OUTPUT[.COMPONENT].FIELD",
                               key=key, found=key)
        output_name, field_name = parts[1], parts[-1]
        component = parts[2] if len(parts) == 4 else None
        matches = [
            r for r in data.get("requirements", [])
            if isinstance(r, dict) and r.get("output") == output_name
            and (component is None or r.get("component") == component)
        ]
        if not matches:
            outputs = sorted({str(r.get("output")) for r in data.get("requirements", [])
                              if isinstance(r, dict)})
            raise ProblemError("no requirement matches this key", key=key, found=output_name,
                               expected="requirements.OUTPUT[.COMPONENT].limit with OUTPUT one of "
                               + ", ".join(outputs), suggestion=suggest(output_name, outputs))
        if field_name not in ("limit", "method"):
            raise ProblemError("only a requirement's limit or method can be swept", key=key,
                               found=field_name, expected="limit or method",
                               suggestion=suggest(field_name, ["limit", "method"]))
        for requirement in matches:
            requirement[field_name] = value
        return
    node: Any = data
    for depth, part in enumerate(parts[:-1]):
        if not isinstance(node, dict) or part not in node:
            options = list(node) if isinstance(node, dict) else []
            raise ProblemError("this key addresses nothing in the problem file", key=key,
                               found=".".join(parts[: depth + 1]),
                               expected="a path of existing tables",
                               suggestion=suggest(part, options))
        node = node[part]
    last = parts[-1]
    if not isinstance(node, dict):
        raise ProblemError("this key addresses nothing in the problem file", key=key, found=key)
    # A new optional key inside an existing table is allowed (e.g. a parameter's size); a
    # misspelling is caught when the edited problem is validated.
    node[last] = value
