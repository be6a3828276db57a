"""The one declaration of an FMU's variables (``fmus/<model>/model.toml``) and what is generated
from it at build time: ``modelDescription.xml`` and the C files ``fmu_variables.h`` (identity,
value references, counts) and ``fmu_variables.c`` (name, causality, start tables, range check).

A declaration is a small TOML file, one line per variable::

    description = "Spring human of Eq. (4)"
    sources = ["spring_human.c"]          # the model's C files (fmi2_cs.c is always added)

    [variables]                           # value references follow this order, per type
    pos_x_m = {causality = "input", unit = "m", start = 0.0, description = "robot position, x"}
    force_x_N = {causality = "output", unit = "N", depends = ["pos_x_m"], description = "force, x"}
    stiffness_N_per_m = {causality = "parameter", unit = "N/m", start = 10.0, min = 0.0, description = "K_h"}
    target_mode = {type = "Integer", causality = "parameter", start = 0, min = 0, max = 1, description = "..."}

Keys of a variable: ``type`` (Real, Integer; default Real), ``causality`` (input, output,
parameter, local), ``unit`` (one of :data:`BASE_UNITS`), ``start`` (required for inputs and
parameters), ``min``/``max`` (checked by the FMU at initialisation and by the system builder
before a run), ``description``, ``depends`` (outputs only, required: the inputs it feeds through
from; ``[]`` for none), ``variability`` (default: fixed for parameters, discrete for other
Integers, continuous otherwise). The C name of a variable is ``VR_`` + its name in capitals
(``stiffness_N_per_m`` -> ``VR_STIFFNESS_N_PER_M``). The GUID is a name-based UUID (SHA-1) of
the model name and the declaration's data, so it changes exactly when the declaration does.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
import uuid
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from wpl_mbd.errors import ConfigError

DECLARATION = "model.toml"
GENERATED_C = ("fmu_variables.h", "fmu_variables.c")

#: SI base-unit exponents of the units a declaration may use (FMI 2.0 <BaseUnit>).
BASE_UNITS = {
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N/s": {"kg": 1, "m": 1, "s": -3},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "kg": {"kg": 1},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "rad": {"rad": 1},
    "rad/m": {"rad": 1, "m": -1},
    "rad/s": {"rad": 1, "s": -1},
    "1": {},
}
TYPES = ("Real", "Integer")
CAUSALITIES = ("input", "output", "parameter", "local")
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")
_KEYS = {"type", "causality", "variability", "unit", "start", "min", "max", "description", "depends"}
_TOP = {"description", "sources", "default_step_s", "variables"}
_CAUSALITY_CODE = {"input": "i", "output": "o", "parameter": "p", "local": "l"}
_NAMESPACE = uuid.UUID("6c1f3b0e-52d4-4b59-9a0b-0e3f7a9d2c11")  # wpl-mbd FMU declarations
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Variable:
    """One declared scalar variable; ``index`` is its 1-based place in ModelVariables."""

    name: str
    type: str
    causality: str
    variability: str
    value_reference: int
    index: int
    unit: str | None = None
    start: float | int | None = None
    min: float | int | None = None
    max: float | int | None = None
    description: str = ""
    depends: tuple[str, ...] = ()

    @property
    def c_name(self) -> str:
        return "VR_" + self.name.upper()


@dataclass(frozen=True)
class Declaration:
    """A parsed, checked ``model.toml``."""

    model: str
    file: Path
    description: str
    sources: tuple[str, ...]
    default_step_s: float
    variables: tuple[Variable, ...]
    data: dict

    def of_type(self, type_: str) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.type == type_)

    @property
    def guid(self) -> str:
        canonical = json.dumps({"model": self.model, **self.data}, sort_keys=True, separators=(",", ":"))
        return "{" + str(uuid.uuid5(_NAMESPACE, canonical)) + "}"

    @property
    def source_files(self) -> tuple[str, ...]:
        """What <SourceFiles> lists and a build compiles: the API, the generated tables, the model."""
        return ("fmi2_cs.c", GENERATED_C[1], *self.sources)


def load_declaration(model_dir: str | Path) -> Declaration:
    """Read and check ``model_dir/model.toml``; raises ConfigError naming the file, key and value."""
    model_dir = Path(model_dir)
    file = model_dir / DECLARATION
    try:
        data = tomllib.loads(file.read_text())
    except FileNotFoundError:
        raise ConfigError(str(file), "<file>", None, "no declaration: every FMU folder needs model.toml") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(file), "<syntax>", None, f"not valid TOML: {e}") from None
    where = str(file)
    for key in data:
        if key not in _TOP:
            raise ConfigError(where, key, data[key], f"unknown key; allowed: {sorted(_TOP)}")
    sources = data.get("sources")
    if not isinstance(sources, list) or not sources or not all(isinstance(s, str) for s in sources):
        raise ConfigError(where, "sources", sources, 'a non-empty list of the model\'s C files, e.g. ["name.c"]')
    for s in sources:
        if not (model_dir / s).is_file():
            raise ConfigError(where, "sources", s, f"no such file in {model_dir}")
    step = data.get("default_step_s", 0.001)
    if not isinstance(step, (int, float)) or isinstance(step, bool) or not step > 0:
        raise ConfigError(where, "default_step_s", step, "a positive number of seconds")
    table = data.get("variables")
    if not isinstance(table, dict) or not table:
        raise ConfigError(where, "variables", table, "a table of variables, one line each: name = {causality = ...}")
    variables = _variables(where, table)
    return Declaration(
        model_dir.name, file, str(data.get("description", "")), tuple(sources), float(step), variables, data
    )


def _number(where: str, key: str, value, type_: str):
    if type_ == "Integer":
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(where, key, value, "an integer (Integer variable)")
        return value
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ConfigError(where, key, value, "a finite number (Real variable)")
    return float(value)


def _variables(where: str, table: dict) -> tuple[Variable, ...]:
    counters = {t: 0 for t in TYPES}
    out: list[Variable] = []
    for index, (name, spec) in enumerate(table.items(), start=1):
        key = f"variables.{name}"
        if not _NAME.match(name):
            raise ConfigError(where, key, name, "a C identifier (letters, digits, _)")
        if not isinstance(spec, dict):
            raise ConfigError(where, key, spec, "an inline table {causality = ..., ...}")
        for k in spec:
            if k not in _KEYS:
                raise ConfigError(where, f"{key}.{k}", spec[k], f"unknown key; allowed: {sorted(_KEYS)}")
        type_ = spec.get("type", "Real")
        if type_ not in TYPES:
            raise ConfigError(where, f"{key}.type", type_, f"one of {TYPES}")
        causality = spec.get("causality")
        if causality not in CAUSALITIES:
            raise ConfigError(where, f"{key}.causality", causality, f"one of {CAUSALITIES}")
        default_variability = (
            "fixed" if causality == "parameter" else "discrete" if type_ == "Integer" else "continuous"
        )
        variability = spec.get("variability", default_variability)
        if variability not in VARIABILITIES:
            raise ConfigError(where, f"{key}.variability", variability, f"one of {VARIABILITIES}")
        unit = spec.get("unit")
        if unit is not None and unit not in BASE_UNITS:
            raise ConfigError(where, f"{key}.unit", unit, f"one of {sorted(BASE_UNITS)}")
        if unit is not None and type_ != "Real":
            raise ConfigError(where, f"{key}.unit", unit, "only Real variables carry a unit")
        values = {k: _number(where, f"{key}.{k}", spec[k], type_) for k in ("start", "min", "max") if k in spec}
        if causality in ("input", "parameter") and "start" not in values:
            raise ConfigError(where, f"{key}.start", None, f"required for an {causality}")
        if causality in ("output", "local") and "start" in values:
            raise ConfigError(where, f"{key}.start", values["start"], "not allowed: outputs and locals are calculated")
        lo, hi, start = values.get("min"), values.get("max"), values.get("start")
        if lo is not None and hi is not None and lo > hi:
            raise ConfigError(where, f"{key}.max", hi, f"must be >= min = {lo}")
        if start is not None and ((lo is not None and start < lo) or (hi is not None and start > hi)):
            raise ConfigError(where, f"{key}.start", start, f"outside [min, max] = [{lo}, {hi}]")
        depends = spec.get("depends")
        if causality == "output":
            if not isinstance(depends, list) or not all(isinstance(d, str) for d in depends):
                raise ConfigError(
                    where,
                    f"{key}.depends",
                    depends,
                    "required for an output: the inputs it feeds through from, [] for none",
                )
        elif depends is not None:
            raise ConfigError(where, f"{key}.depends", depends, "only outputs have depends")
        out.append(
            Variable(
                name,
                type_,
                causality,
                variability,
                counters[type_],
                index,
                unit,
                start,
                lo,
                hi,
                str(spec.get("description", "")),
                tuple(depends or ()),
            )
        )
        counters[type_] += 1
    by_name = {v.name: v for v in out}
    for v in out:
        for d in v.depends:
            if d not in by_name or by_name[d].causality != "input":
                inputs = [u.name for u in out if u.causality == "input"]
                raise ConfigError(where, f"variables.{v.name}.depends", d, f"not an input; inputs: {inputs}")
    if not any(v.type == "Real" for v in out):
        raise ConfigError(where, "variables", None, "at least one Real variable is needed")
    return tuple(out)


# ----------------------------------------------------------------------------- modelDescription.xml


def _fmt(value) -> str:
    return repr(float(value)) if isinstance(value, float) else str(value)


def model_description_xml(decl: Declaration) -> str:
    """The FMI 2.0 co-simulation modelDescription.xml of ``decl``."""
    name = decl.model
    units = sorted({v.unit for v in decl.variables if v.unit is not None}, key=list(BASE_UNITS).index)
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{decl.guid}"',
        f"  description={quoteattr(decl.description)}",
        '  author="wpl-mbd" version="0.1.0" generationTool="wpl-mbd (variables generated from model.toml)"',
        '  variableNamingConvention="flat" numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{name}" needsExecutionTool="false"',
        '    canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"',
        '    maxOutputDerivativeOrder="0" canRunAsynchronuously="false"',
        '    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"',
        '    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">',
        "    <SourceFiles>",
        *(f'      <File name="{f}"/>' for f in decl.source_files),
        "    </SourceFiles>",
        "  </CoSimulation>",
        "  <UnitDefinitions>",
    ]
    for u in units:
        base = " ".join(f'{k}="{e}"' for k, e in BASE_UNITS[u].items())
        lines.append(f'    <Unit name="{u}"><BaseUnit {base}/></Unit>' if base else f'    <Unit name="{u}"/>')
    lines += [
        "  </UnitDefinitions>",
        "  <LogCategories>",
        '    <Category name="logEvents" description="model events (iterations, re-grips, samples)"/>',
        '    <Category name="logStatusWarning"/>',
        '    <Category name="logStatusError"/>',
        '    <Category name="logAll"/>',
        "  </LogCategories>",
        f'  <DefaultExperiment startTime="0.0" stepSize="{_fmt(decl.default_step_s)}"/>',
        "  <ModelVariables>",
    ]
    for v in decl.variables:
        initial = (
            ' initial="exact"'
            if v.causality == "parameter"
            else (' initial="calculated"' if v.causality in ("output", "local") else "")
        )
        lines.append(
            f'    <!-- {v.index} --><ScalarVariable name="{v.name}" valueReference="{v.value_reference}" '
            f'causality="{v.causality}" variability="{v.variability}"{initial}'
        )
        lines.append(f"      description={quoteattr(v.description)}>")
        attrs = "".join(
            f' {k}="{_fmt(getattr(v, k))}"' for k in ("unit", "min", "max", "start") if getattr(v, k) is not None
        )
        lines.append(f"      <{v.type}{attrs}/>")
        lines.append("    </ScalarVariable>")
    index = {v.name: v.index for v in decl.variables}
    outputs = [v for v in decl.variables if v.causality == "output"]
    lines += ["  </ModelVariables>", "  <ModelStructure>"]
    if outputs:
        lines.append("    <Outputs>")
        lines += [
            f'      <Unknown index="{v.index}" dependencies="{" ".join(str(index[d]) for d in v.depends)}"/>'
            for v in outputs
        ]
        lines += ["    </Outputs>", "    <InitialUnknowns>"]
        lines += [f'      <Unknown index="{v.index}"/>' for v in outputs]
        lines.append("    </InitialUnknowns>")
    lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- C tables


def _c_string(s: str) -> str:
    return json.dumps(s)  # a JSON string of ASCII names is a valid C string literal


def _c_real(x: float) -> str:
    return repr(float(x)) if float(x) != 0.0 or math.copysign(1.0, x) > 0 else "-0.0"


def variables_header(decl: Declaration) -> str:
    """``fmu_variables.h``: identity, value references (``VR_<NAME>``), counts, table declarations."""
    reals, ints = decl.of_type("Real"), decl.of_type("Integer")
    lines = [
        f"/* fmu_variables.h - generated from {decl.model}/{DECLARATION} by wpl_mbd.fmu_declaration: do not edit */",
        "#ifndef FMU_VARIABLES_H",
        "#define FMU_VARIABLES_H",
        "",
        f'#define MODEL_IDENTIFIER "{decl.model}"',
        f'#define MODEL_GUID "{decl.guid}"',
        f"#define N_REAL {len(reals)}",
        f"#define N_INTEGER {len(ints)}",
        "",
    ]
    for label, group in (("Real", reals), ("Integer", ints)):
        if group:
            lines.append(f"enum {{ /* {label} value references */")
            lines += [f"    {v.c_name} = {v.value_reference}, /* {v.causality} {v.name} */" for v in group]
            lines.append("};")
    lines += [
        "",
        "/* causality code ('i', 'o', 'p', 'l'), name and start value of each variable, by value reference */",
        "WPL_INTERNAL extern const char REAL_CAUSALITY[N_REAL];",
        "WPL_INTERNAL extern const char *const REAL_NAMES[N_REAL];",
        "WPL_INTERNAL extern const double REAL_START[N_REAL];",
    ]
    if ints:
        lines += [
            "WPL_INTERNAL extern const char INTEGER_CAUSALITY[N_INTEGER];",
            "WPL_INTERNAL extern const char *const INTEGER_NAMES[N_INTEGER];",
            "WPL_INTERNAL extern const int INTEGER_START[N_INTEGER];",
        ]
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def variables_source(decl: Declaration) -> str:
    """``fmu_variables.c``: the tables of ``fmu_variables.h`` and ``wpl_check_ranges``."""
    reals, ints = decl.of_type("Real"), decl.of_type("Integer")
    lines = [
        f"/* fmu_variables.c - generated from {decl.model}/{DECLARATION} by wpl_mbd.fmu_declaration: do not edit */",
        '#include "wpl_fmu.h"',
        "",
    ]

    def table(ctype, name, items):
        lines.append(f"const {ctype} {name} = {{")
        lines.extend(f"    {item}," for item in items)
        lines.append("};")

    table("char", "REAL_CAUSALITY[N_REAL]", [f"'{_CAUSALITY_CODE[v.causality]}' /* {v.name} */" for v in reals])
    table("char *const", "REAL_NAMES[N_REAL]", [_c_string(v.name) for v in reals])
    table("double", "REAL_START[N_REAL]", [f"{_c_real(v.start or 0.0)} /* {v.name} */" for v in reals])
    if ints:
        table(
            "char", "INTEGER_CAUSALITY[N_INTEGER]", [f"'{_CAUSALITY_CODE[v.causality]}' /* {v.name} */" for v in ints]
        )
        table("char *const", "INTEGER_NAMES[N_INTEGER]", [_c_string(v.name) for v in ints])
        table("int", "INTEGER_START[N_INTEGER]", [f"{int(v.start or 0)} /* {v.name} */" for v in ints])
    lines += [
        "",
        "/* the declared min/max of every parameter, checked before model_initialize */",
        "fmi2Status wpl_check_ranges(Instance *c) {",
    ]
    for v in decl.variables:
        if v.causality != "parameter" or (v.min is None and v.max is None):
            continue
        arr, fmt = ("c->r", "%.17g") if v.type == "Real" else ("c->i", "%d")
        value = f"{arr}[{v.c_name}]"
        lo = _c_real(v.min) if v.type == "Real" and v.min is not None else v.min
        hi = _c_real(v.max) if v.type == "Real" and v.max is not None else v.max
        cond = " && ".join(
            c
            for c in (f"{value} >= {lo}" if v.min is not None else "", f"{value} <= {hi}" if v.max is not None else "")
            if c
        )
        lines += [
            f"    if (!({cond})) {{",
            f'        wpl_log(c, fmi2Error, "logStatusError", "{v.name} = {fmt} is outside its declared range '
            f'[{"-inf" if v.min is None else _fmt(v.min)}, {"inf" if v.max is None else _fmt(v.max)}]", '
            f"{value if v.type == 'Real' else '(int)' + value});",
            "        return fmi2Error;",
            "    }",
        ]
    lines += ["    (void)c;", "    return fmi2OK;", "}", ""]
    return "\n".join(lines)


def write_generated(decl: Declaration, directory: str | Path) -> dict[str, Path]:
    """Write modelDescription.xml, fmu_variables.h and fmu_variables.c into ``directory``."""
    directory = Path(directory)
    texts = {
        "modelDescription.xml": model_description_xml(decl),
        GENERATED_C[0]: variables_header(decl),
        GENERATED_C[1]: variables_source(decl),
    }
    out = {}
    for name, text in texts.items():
        (directory / name).write_text(text)
        out[name] = directory / name
    return out
