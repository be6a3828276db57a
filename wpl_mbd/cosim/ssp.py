"""Export an FMU-only system as an SSP 1.0 package, runnable in ``fmpy.ssp.simulate_ssp``.

The package is a zip with ``SystemStructure.ssd`` and ``resources/<component>.fmu`` (each FMU
byte-identical to the one our master ran). The SSD holds one ``ssd:Component`` per component,
every connection, one ``ssd:Connector`` per output, parameter and connected input (type
``ssc:Real``/``Integer``/``Boolean`` from the model description, ``unit`` on Real connectors with
the unit defined in ``ssd:Units``), the parameter values the system file sets as a
``ssd:ParameterBinding`` with an inline ``ssv:ParameterSet``, and ``ssd:DefaultExperiment``
(start and stop time; the communication step in an annotation, SSD 1.0 has no element for it).

Parameters. ``fmpy.ssp.simulate_ssp`` (0.3.x) parses the ParameterBindings but never applies
them: it applies only its ``parameter_set`` argument (names ``<component>.<variable>``, set
before ``fmi2EnterInitializationMode``, which is where SSP says bindings apply). The values stay
in the SSD, the standard's place for them, and the FMUs stay unmodified; :func:`ssp_parameter_set`
builds that argument from the SSD's bindings (typed values: fmpy would set a Boolean parsed
from ``"false"`` to true)::

    simulate_ssp(path, parameter_set=ssp_parameter_set(path), **ssp_experiment(path))

Unconnected inputs are not listed by default: SSP requires connectors only where connections
use them, and simulate_ssp (0.3.32) cannot run an SSD that lists an unconnected input: its
``get_connections`` fails with UnboundLocalError, or, when another input of the component was
listed before it, silently feeds it from that input's source. Left out, such inputs keep the
FMU's start value, as in our master (``msd_human.learning`` starts at 1). ``all_inputs=True``
lists them anyway (a valid SSD, for other tools).

Index relation with our master. Our master (Gauss-Seidel) records row k at t_k = t0 + k h with
the outputs at t_k, read after the inputs of t_k are set, then steps. simulate_ssp (Jacobi) at
each step sets every input from the connector values of the previous step (0.0 before the
first), calls doStep(tau_j, h) on every FMU, reads the outputs, copies them along the
connections and records row j under the step's start time tau_j (tau accumulated as
tau += h). So row j of fmpy holds the outputs at t_{j+1}, and each input connector holds its
source's output at t_{j+1}::

    fmpy[j]["c.out"] == ours[j + 1]["c.out"]
    fmpy[j]["c.in"]  == ours[j + 1][source of c.in]          j = 0 .. min(M, N - 1) - 1
    fmpy["time"][j]  == ours["time_s"][j] (to rounding)       (N = our rows, M = fmpy's)

for every signal except the outputs a connected input feeds through to, provided
(1) no connection starts at such an output (no feedthrough on the connected paths), (2) no
connection is ``delayed``, and (3) every connected output is 0 at the start time (fmpy's first
step feeds 0.0 to the connected inputs, our master the initial outputs). Our row 0 has no fmpy
counterpart, and fmpy's last row (outputs at the stop time) none of ours. An output g(x, u) fed
through from a connected input u reads ``fmpy[j] = g(x_{j+1}, u_j)`` where ours reads
``g(x_{j+1}, u_{j+1})``: fmpy reads it after doStep, before the new inputs are set.
:func:`feedthrough_outputs` lists those outputs and :func:`index_relation_holds` checks (1) and
(2); (3) is a property of the run. The times differ by rounding only: fmpy passes the
accumulated tau_j to doStep where our master passes t0 + j h, so the FMUs see times some 1e-12 s
apart after 10^4 steps of 1 ms (signals agree to ~1e-13 of their peak); with a binary-exact
step such as 2**-10 s the two are bit-identical.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import zipfile
from pathlib import Path

from ..errors import ConfigError, WplError

NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
#: Namespace and annotation type of the wpl-mbd annotations (communication step, delayed connections).
WPL_NS = "urn:wpl-mbd:ssp:1"
ANNOTATION_TYPE = "org.wpl-mbd.cosim"
#: OMSimulator's annotation (namespace as OMSimulator writes it): the system's fixed-step master.
OMS_NS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
OMS_ANNOTATION_TYPE = "org.openmodelica"
FMU_MIME = "application/x-fmu-sharedlibrary"
_KINDS = ("input", "output", "parameter", "calculatedParameter")  # FMI 2.0 causality = SSD connector kind
_DIMENSIONLESS = ("1", "-")
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # fixed entry times: the same system gives the same bytes


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _xs_double(value: float) -> str:
    value = float(value)
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "INF" if value > 0 else "-INF"
    return repr(value)


def _unit_name(var) -> str | None:
    if var.unit is not None:
        return var.unit
    return var.declaredType.unit if var.declaredType is not None else None


def _unit_xml(parent, unit) -> None:
    from lxml import etree

    u = etree.SubElement(parent, _q("ssc", "Unit"), name=unit.name)
    base = etree.SubElement(u, _q("ssc", "BaseUnit"))  # required, also when dimensionless
    b = unit.baseUnit
    if b is not None:
        for key in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
            if getattr(b, key):
                base.set(key, str(int(getattr(b, key))))
        if b.factor != 1.0:
            base.set("factor", _xs_double(b.factor))
        if b.offset != 0.0:
            base.set("offset", _xs_double(b.offset))


def _base_key(unit) -> tuple:
    b = unit.baseUnit
    if b is None:
        return (0,) * 8 + (1.0, 0.0)
    return (b.kg, b.m, b.s, b.A, b.K, b.mol, b.cd, b.rad, float(b.factor), float(b.offset))


def _check_fmu_only(built) -> None:
    from ..components.fmu import FmuComponent

    for name, cfg in built.spec.components.items():
        if cfg.kind != "fmu" or not isinstance(built.system.components.get(name), FmuComponent):
            raise ConfigError(
                str(built.file), f"components.{name}.kind", cfg.kind, "SSP export needs an FMU-only system"
            )


def _check_single_rate(built) -> None:
    """SSP 1.0 has no per-component communication step: refuse a multi-rate system."""
    for name, cfg in built.spec.components.items():
        if cfg.step_s is not None and built.spec.multiples()[name] != 1:
            raise ConfigError(
                str(built.file),
                f"components.{name}.step_s",
                cfg.step_s,
                f"SSP 1.0 cannot express a component's own communication step (ssd:Component and "
                f"ssd:DefaultExperiment have none; fmpy.ssp.simulate_ssp steps every FMU with one "
                f"step_size): export a single-rate system (leave step_s out or set it to "
                f"system.step_s = {built.spec.system.step_s:g} s)",
            )


def feedthrough_outputs(built) -> list[str]:
    """The outputs ("component.port") that a connected input feeds through to, in component order."""
    system = built.system
    fed: dict[str, set[str]] = {}
    for conn in system.connections:
        comp, port = conn.dst.split(".", 1)
        fed.setdefault(comp, set()).add(port)
    out = []
    for name, comp in system.components.items():
        desc = comp.description
        out += [f"{name}.{o}" for o in desc.output_names if any(desc.feeds_through(i, o) for i in fed.get(name, ()))]
    return out


def index_relation_holds(built) -> bool:
    """Conditions (1) and (2) of the module's index relation: no connection starts at an output
    fed through from a connected input, and no connection is delayed."""
    through = set(feedthrough_outputs(built))
    return not any(c.delayed or c.src in through for c in built.system.connections)


def ssp_identifier(name: str) -> str:
    """``name`` as an identifier OMSimulator accepts (``[a-zA-Z][a-zA-Z0-9_]*``): every other
    character becomes ``_``, and a name not starting with a letter gets ``c_`` in front."""
    ident = re.sub(r"[^a-zA-Z0-9_]", "_", name)
    return ident if re.match(r"[a-zA-Z]", ident) else "c_" + ident


def element_names(built) -> dict[str, str]:
    """Component name -> its SSD element name: the name itself when it is a valid identifier,
    else :func:`ssp_identifier` of it, with ``_2``, ``_3``, ... when that is taken."""
    names = list(built.spec.components)
    out = {n: n for n in names if ssp_identifier(n) == n}
    taken = set(out.values())
    for name in names:
        if name in out:
            continue
        base = ident = ssp_identifier(name)
        n = 2
        while ident in taken:
            ident, n = f"{base}_{n}", n + 1
        out[name] = ident
        taken.add(ident)
    return {n: out[n] for n in names}


def _renamed(original: str, ident: str, text: str) -> str:
    """A description that keeps the system file's name when the SSD had to change it."""
    if original == ident:
        return text
    return f"{text} [wpl-mbd name: '{original}']" if text else f"wpl-mbd name: '{original}'"


def _typed_value(parent, prefix: str, var, value, unit_of) -> None:
    """The ``ssv:`` value element of a typed parameter value."""
    from lxml import etree

    if var.type == "Real":
        v = etree.SubElement(parent, _q(prefix, "Real"), value=_xs_double(value))
        unit = unit_of(var)
        if unit is not None:
            v.set("unit", unit)
    elif var.type == "Boolean":
        etree.SubElement(parent, _q(prefix, "Boolean"), value="true" if value else "false")
    elif var.type == "Integer":
        etree.SubElement(parent, _q(prefix, "Integer"), value=str(int(value)))
    elif var.type == "String":
        etree.SubElement(parent, _q(prefix, "String"), value=str(value))
    else:  # Enumeration: SSV gives the item name
        item = next(n for n, i in var.items if i == int(value))
        etree.SubElement(parent, _q(prefix, "Enumeration"), value=item)


def _build_ssd(built, all_inputs: bool):
    from lxml import etree

    from ..version import __version__

    spec, system = built.spec, built.system
    file = str(built.file)
    connected = {c.dst for c in system.connections}
    units: dict[str, object] = {}  # name -> fmpy Unit, shared by all FMUs of the SSD
    enums: dict[str, tuple] = {}  # name -> ((item, value), ...), shared likewise
    idents = element_names(built)
    system_ident = ssp_identifier(spec.system.name)

    root = etree.Element(
        _q("ssd", "SystemStructureDescription"),
        nsmap={**NS, "oms": OMS_NS, "wpl": WPL_NS},
        version="1.0",
        name=system_ident,
        generationTool=f"wpl-mbd {__version__}",
    )
    root.set("description", _renamed(spec.system.name, system_ident, spec.system.description))
    sys_el = etree.SubElement(root, _q("ssd", "System"), name=system_ident)
    elements = etree.SubElement(sys_el, _q("ssd", "Elements"))

    def use_unit(var, comp_name: str, defs: dict) -> str | None:
        name = _unit_name(var)
        if name is None:
            return None
        definition = defs.get(name)
        if definition is None or (definition.baseUnit is None and name not in _DIMENSIONLESS):
            return None  # no SI definition in the FMU: leave the unit to the FMU (the SSD default)
        known = units.get(name)
        if known is not None and _base_key(known) != _base_key(definition):
            raise ConfigError(
                file,
                f"components.{comp_name}.model",
                spec.components[comp_name].model,
                f"unit '{name}' is defined differently from another FMU of the system; "
                "the SSD has one definition per unit name",
            )
        units.setdefault(name, definition)
        return name

    def use_enum(var, comp_name: str) -> str:
        known = enums.get(var.declared_type)
        if known is not None and known != var.items:
            raise ConfigError(
                file,
                f"components.{comp_name}.model",
                spec.components[comp_name].model,
                f"enumeration '{var.declared_type}' has other items than in another FMU of the "
                "system; the SSD has one definition per enumeration name",
            )
        enums.setdefault(var.declared_type, var.items)
        return var.declared_type

    for name in spec.components:
        comp = system.components[name]
        ident = idents[name]
        md = comp.info.model_description
        defs = {u.name: u for u in md.unitDefinitions}
        mvars = {v.name: v for v in md.modelVariables}
        el = etree.SubElement(
            elements,
            _q("ssd", "Component"),
            name=ident,
            type=FMU_MIME,
            source=f"resources/{ident}.fmu",
            implementation="CoSimulation",
        )
        text = _renamed(name, ident, md.description or "")
        if text:
            el.set("description", text)
        connectors = etree.SubElement(el, _q("ssd", "Connectors"))
        for var in md.modelVariables:
            kind = var.causality
            if kind not in _KINDS:
                continue
            if kind == "input" and not all_inputs and f"{name}.{var.name}" not in connected:
                continue
            c = etree.SubElement(connectors, _q("ssd", "Connector"), name=var.name, kind=kind)
            if var.description:
                c.set("description", var.description)
            if var.type == "Enumeration":
                etree.SubElement(c, _q("ssc", "Enumeration"), name=use_enum(comp.info.variables[var.name], name))
            else:
                t = etree.SubElement(c, _q("ssc", var.type))
                unit = use_unit(var, name, defs) if var.type == "Real" else None
                if unit is not None:
                    t.set("unit", unit)
        if len(connectors) == 0:
            el.remove(connectors)
        values = {**comp.parameters, **getattr(comp, "start_values", {})}
        if values:
            bindings = etree.SubElement(el, _q("ssd", "ParameterBindings"))
            binding = etree.SubElement(
                bindings,
                _q("ssd", "ParameterBinding"),
                description=f"parameter and start values set by {Path(file).name}",
            )
            holder = etree.SubElement(binding, _q("ssd", "ParameterValues"))
            pset = etree.SubElement(holder, _q("ssv", "ParameterSet"), version="1.0", name=ident)
            params = etree.SubElement(pset, _q("ssv", "Parameters"))
            pset_units: dict[str, object] = {}

            def unit_of(var, _name=name, _defs=defs, pset_units=pset_units):
                unit = use_unit(var, _name, _defs)
                if unit is not None:
                    pset_units[unit] = units[unit]
                return unit

            for pname, value in values.items():
                p = etree.SubElement(params, _q("ssv", "Parameter"), name=pname)
                _typed_value(p, "ssv", comp.info.variables[pname], value, lambda _v, _m=mvars[pname]: unit_of(_m))
            if pset_units:
                u_el = etree.SubElement(pset, _q("ssv", "Units"))
                for definition in pset_units.values():
                    _unit_xml(u_el, definition)

    if system.connections:
        conns = etree.SubElement(sys_el, _q("ssd", "Connections"))
        for conn in system.connections:
            (sc, sp), (dc, dp) = conn.src.split(".", 1), conn.dst.split(".", 1)
            c = etree.SubElement(
                conns,
                _q("ssd", "Connection"),
                startElement=idents[sc],
                startConnector=sp,
                endElement=idents[dc],
                endConnector=dp,
            )
            if conn.delayed or conn.conversion:  # SSP has neither; keep our flags as an annotation
                notes = etree.SubElement(c, _q("ssd", "Annotations"))
                note = etree.SubElement(notes, _q("ssc", "Annotation"), type=ANNOTATION_TYPE)
                flags = etree.SubElement(note, f"{{{WPL_NS}}}Connection")
                if conn.delayed:
                    flags.set("delayed", "true")
                if conn.conversion:
                    flags.set("conversion", conn.conversion)
    # OMSimulator takes the system's kind and master from this annotation (other tools ignore it)
    notes = etree.SubElement(sys_el, _q("ssd", "Annotations"))
    note = etree.SubElement(notes, _q("ssc", "Annotation"), type=OMS_ANNOTATION_TYPE)
    info = etree.SubElement(etree.SubElement(note, f"{{{OMS_NS}}}Annotations"), f"{{{OMS_NS}}}SimulationInformation")
    etree.SubElement(
        info, f"{{{OMS_NS}}}FixedStepMaster", description="oms-ma", stepSize=_xs_double(spec.system.step_s)
    )

    if enums:
        e_el = etree.SubElement(root, _q("ssd", "Enumerations"))
        for ename, items in enums.items():
            enum = etree.SubElement(e_el, _q("ssc", "Enumeration"), name=ename)
            for item, value in items:
                etree.SubElement(enum, _q("ssc", "Item"), name=item, value=str(value))
    if units:
        u_el = etree.SubElement(root, _q("ssd", "Units"))
        for definition in units.values():
            _unit_xml(u_el, definition)
    experiment = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime="0.0")
    if spec.system.stop_time_s is not None:
        experiment.set("stopTime", _xs_double(spec.system.stop_time_s))
    notes = etree.SubElement(experiment, _q("ssd", "Annotations"))
    note = etree.SubElement(notes, _q("ssc", "Annotation"), type=ANNOTATION_TYPE)
    etree.SubElement(
        note,
        f"{{{WPL_NS}}}FixedStepMaster",
        stepSize=_xs_double(spec.system.step_s),
        algorithm="gauss-seidel",
        recordEverySteps=str(spec.system.record_every_steps),
    )
    return root


def _schema(name: str):
    import fmpy.ssp.ssd as ssd
    from lxml import etree

    return etree.XMLSchema(file=os.path.join(os.path.dirname(ssd.__file__), "schema", name))


def validate_ssp(path: str | os.PathLike, label: str | None = None) -> None:
    """Validate SystemStructure.ssd with fmpy's SSP 1.0 schema (``read_ssd(validate=True)``) and each
    inline ``ssv:ParameterSet`` with the parameter values schema (the SSD schema takes them laxly)."""
    from fmpy.ssp.ssd import read_ssd
    from lxml import etree

    try:
        read_ssd(str(path), validate=True)
    except Exception as e:
        raise WplError(f"{label or path}: {e}") from e
    with zipfile.ZipFile(path) as zf:
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
    schema = _schema("SystemStructureParameterValues.xsd")
    for pset in root.iter(_q("ssv", "ParameterSet")):
        if not schema.validate(etree.ElementTree(pset)):
            raise WplError(f"{label or path}: inline ParameterSet '{pset.get('name')}': {schema.error_log}")


def export_ssp(built, out_path: str | os.PathLike, *, all_inputs: bool = False) -> Path:
    """Write ``built`` (a :class:`~wpl_mbd.assembly.BuiltSystem` of FMUs only) as an SSP 1.0 file.

    Raises :class:`ConfigError` for a component that is not an FMU, or one with its own
    communication step (SSP 1.0 has one step for the system). The file is validated
    (:func:`validate_ssp`) before it replaces ``out_path``. ``all_inputs`` also lists the
    unconnected inputs as connectors (see the module docstring for why they are left out).
    """
    from lxml import etree

    _check_fmu_only(built)
    _check_single_rate(built)
    root = _build_ssd(built, all_inputs)
    xml = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w") as zf:
            info = zipfile.ZipInfo("SystemStructure.ssd", _ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, xml)
            for name, ident in element_names(built).items():
                info = zipfile.ZipInfo(f"resources/{ident}.fmu", _ZIP_TIME)
                info.compress_type = zipfile.ZIP_STORED  # an FMU is a zip already
                zf.writestr(info, Path(built.system.components[name].info.path).read_bytes())
        validate_ssp(tmp, str(out))
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out


def _element_path(element) -> str:
    """fmpy's hierarchical name of an element: its systems' names below the root, dot-joined."""
    names = []
    while element is not None and element.parent is not None:
        names.append(element.name)
        element = element.parent
    return ".".join(reversed(names))


def ssp_parameter_set(path: str | os.PathLike):
    """The ``parameter_set`` for ``fmpy.ssp.simulate_ssp`` from the SSD's ParameterBindings.

    Names are ``<component>.<variable>`` (hierarchical for nested systems); values are typed
    (float, int, bool). Bindings later in an element and on higher levels take precedence,
    as SSP 1.0 specifies; ``prefix`` is applied. Parameter mappings are not supported.
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet, System, find_components, read_ssd

    ssd = read_ssd(str(path), validate=True)
    ssd.system.parent = None
    values: dict[str, tuple[str, object]] = {}

    from lxml import etree

    with zipfile.ZipFile(path) as zf:
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
    items: dict[str, set[int]] = {}  # enumeration item name -> its values over the SSD's enumerations
    for item in root.iterfind(f"{_q('ssd', 'Enumerations')}/{_q('ssc', 'Enumeration')}/{_q('ssc', 'Item')}"):
        items.setdefault(item.get("name"), set()).add(int(item.get("value")))

    def convert(p):
        if p.type == "Real":
            return float(p.value)
        if p.type == "Integer":
            return int(p.value)
        if p.type == "Boolean":
            return p.value.strip() in ("true", "1")
        if p.type == "Enumeration" and len(items.get(p.value, ())) == 1:
            return next(iter(items[p.value]))  # simulate_ssp sets an Enumeration by its value
        if p.type == "Enumeration":
            raise WplError(f"{path}: parameter '{p.name}' = {p.value!r}: not one item of the SSD's enumerations")
        raise WplError(
            f"{path}: parameter '{p.name}' is of type {p.type}: simulate_ssp (fmpy 0.3) sets Real, "
            "Integer, Boolean and Enumeration values only"
        )

    def visit(element) -> None:  # children first: bindings of higher levels override
        if isinstance(element, System):
            for child in element.elements:
                visit(child)
        base = _element_path(element)
        for binding in element.parameterBindings:
            if any(m.mappingEntries for m in binding.parameterMapping):
                raise WplError(f"{path}: element '{element.name}': parameter mappings are not supported")
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    name = (binding.prefix or "") + p.name
                    full = f"{base}.{name}" if base else name
                    values.pop(full, None)
                    values[full] = (p.type, convert(p))

    visit(ssd.system)
    # simulate_ssp matches a parameter to a component with name.startswith(component path)
    components = [_element_path(c) for c in find_components(ssd.system)]
    for full in values:
        for comp in components:
            if full.startswith(comp) and not full.startswith(comp + "."):
                raise WplError(
                    f"{path}: parameter '{full}' would be applied to component '{comp}' by "
                    "simulate_ssp (it matches by name prefix); rename the component"
                )
    pset = ParameterSet(name=ssd.name)
    pset.parameters = [Parameter(name=n, type=t, value=v) for n, (t, v) in values.items()]
    return pset


def ssp_experiment(path: str | os.PathLike) -> dict[str, float]:
    """``start_time``, ``stop_time`` and ``step_size`` keyword arguments for ``simulate_ssp``
    from the SSD's DefaultExperiment and the wpl-mbd annotation (absent values are left out)."""
    from lxml import etree

    with zipfile.ZipFile(path) as zf:
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
    out: dict[str, float] = {}
    exp = root.find(_q("ssd", "DefaultExperiment"))
    if exp is not None:
        for attr, key in (("startTime", "start_time"), ("stopTime", "stop_time")):
            if exp.get(attr) is not None:
                out[key] = float(exp.get(attr))
        master = exp.find(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}/{{{WPL_NS}}}FixedStepMaster")
        if master is not None and master.get("stepSize") is not None:
            out["step_size"] = float(master.get("stepSize"))
    return out
