"""``wpl-mbd new-model NAME --from MODEL --kind fmu|python``: a new human model from an existing one.

Writes, never overwriting a file:

- ``kind = "fmu"``: ``fmus/NAME/`` (``model.toml``, ``config.h``, ``NAME.c``) copied from
  ``fmus/MODEL/``; the identity (model name, GUID, value references) follows from the folder name
  and the declaration, so nothing else needs renaming.
- ``kind = "python"``: ``wpl_mbd/components/NAME.py`` (the class of MODEL, renamed) and its line in
  :data:`wpl_mbd.assembly.registry.BUILTIN`, the one place Python models are registered.
- ``models/systems/NAME.toml``: the paper's simulation (Section IV: controller, ideal robot) with
  the new model as the human, wired by port name.
- ``tests/test_NAME.py``: builds/validates it, checks its force against ``expected_force`` (the
  closed form of MODEL until the user writes theirs) and runs the system file.

The new model builds, validates, runs and is tested before its physics is changed.
"""

from __future__ import annotations

import importlib
import keyword
import re
import shutil
from pathlib import Path

from .config.values import MAX_IDENTIFIER
from .errors import WplError

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("fmu", "python")
_NAME = re.compile(r"[a-z][a-z0-9_]*")
#: The longest NAME: it becomes file names (``tests/test_NAME.py``), a C and Python identifier and a
#: component's columns; the same bound as component and port names (``config.values.MAX_IDENTIFIER``).
MAX_NAME = MAX_IDENTIFIER
_REGISTRY_MARK = "    # new-model adds Python models above this line\n"


class ScaffoldError(WplError, ValueError):
    """new-model cannot write the model: names the argument or file and what is allowed."""


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def _check(name: str, source: str, kind: str, root: Path) -> None:
    from .assembly import registry

    if kind not in KINDS:
        raise ScaffoldError(f"--kind = {kind!r}: must be one of {KINDS}")
    if not _NAME.fullmatch(name) or len(name) > MAX_NAME or keyword.iskeyword(name):
        long = f" ({len(name)} characters)" if len(name) > MAX_NAME else ""
        keyword_ = " (a Python keyword)" if keyword.iskeyword(name) else ""
        shown = repr(name) if len(name) <= 2 * MAX_NAME else f"{name[:MAX_NAME]!r}..."
        raise ScaffoldError(
            f"NAME = {shown}{long}{keyword_}: must be a lower-case identifier (a letter, then letters, digits, _; "
            f"at most {MAX_NAME} characters, not a Python keyword), e.g. saturating_spring"
        )
    known = registry.models(kind)
    if source not in known:
        raise ScaffoldError(f"--from = {source!r}: not a {kind} model; {kind} models: {list(known)}")
    if name in registry.models("fmu") or name in registry.models("python"):
        raise ScaffoldError(f"NAME = {name!r}: a model of that name exists already")
    for path in _targets(name, kind, root):
        if path.exists():
            raise ScaffoldError(f"{path} exists already: new-model does not overwrite files")


def _targets(name: str, kind: str, root: Path) -> list[Path]:
    model = root / "fmus" / name if kind == "fmu" else root / "wpl_mbd" / "components" / f"{name}.py"
    return [model, root / "models" / "systems" / f"{name}.toml", root / "tests" / f"test_{name}.py"]


def new_model(name: str, source: str = "spring_human", kind: str = "fmu", root: str | Path | None = None) -> list[Path]:
    """Write the files of model ``name`` (of ``kind``) copied from ``source``; returns the paths written."""
    root = Path(root) if root is not None else ROOT
    _check(name, source, kind, root)
    ports = _ports(source, kind, root)
    system = _system_file(name, source, kind, ports)  # checks the wiring before anything is written
    written = _write_fmu(name, source, root) if kind == "fmu" else _write_python(name, source, root)
    target = root / "models" / "systems" / f"{name}.toml"
    target.write_text(system)
    test = root / "tests" / f"test_{name}.py"
    test.write_text(_test_file(name, source, kind))
    return [*written, target, test]


# ----------------------------------------------------------------------------- the model


def _ports(source: str, kind: str, root: Path) -> tuple[list[tuple[str, bool]], list[str], list[tuple[str, object]]]:
    """(inputs with 'required', outputs, parameters with defaults) of the source model."""
    if kind == "fmu":
        from .fmu_declaration import load_declaration

        decl = load_declaration(root / "fmus" / source)
        inputs = [(v.name, False) for v in decl.variables if v.causality == "input"]
        outputs = [v.name for v in decl.variables if v.causality == "output"]
        params: list[tuple[str, object]] = [(v.name, v.start) for v in decl.variables if v.causality == "parameter"]
        return inputs, outputs, params
    from .assembly import registry

    desc = registry.describe("python", source)
    return (
        [(p.name, p.required) for p in desc.inputs],
        list(desc.output_names),
        [(p.name, p.start) for p in desc.parameters],
    )


def _write_fmu(name: str, source: str, root: Path) -> list[Path]:
    src, dst = root / "fmus" / source, root / "fmus" / name
    shutil.copytree(src, dst)
    (dst / f"{source}.c").rename(dst / f"{name}.c")
    toml = (dst / "model.toml").read_text()
    toml = re.sub(r"^sources = \[.*\]$", f'sources = ["{name}.c"]', toml, count=1, flags=re.M)
    toml = re.sub(r"^# [^\n]*\n# [^\n]*\n", "", toml, count=1)
    header = (
        f"# {name}: every variable of the FMU, one line each (new-model copied it from {source}).\n"
        "# Value references follow this order, per type; modelDescription.xml, the C enum and tables and the\n"
        "# GUID are generated from this file at build time (wpl_mbd/fmu_declaration.py). A parameter is one line.\n"
    )
    (dst / "model.toml").write_text(header + toml)
    c = (dst / f"{name}.c").read_text()
    (dst / f"{name}.c").write_text(
        f"/* {name}.c - written by wpl-mbd new-model from {source}.c: its physics until you\n"
        f" * change it (model_outputs, model_do_step). */\n" + c
    )
    return [dst]


def _module_of(source: str) -> tuple[str, str]:
    from .assembly import registry

    module, _, cls = registry.BUILTIN[("python", source)].partition(":")
    return module, cls


def _write_python(name: str, source: str, root: Path) -> list[Path]:
    module, cls = _module_of(source)
    src = root / Path(*module.split(".")).with_suffix(".py")
    if not src.is_file():
        raise ScaffoldError(f"--from = {source!r}: its module {src} is not in this project")
    text = src.read_text()
    new_cls = _camel(name)
    text = re.sub(rf"\b{cls}\b", new_cls, text)
    text = text.replace(f'kind="{source}"', f'kind="{name}"')
    if text.startswith('"""'):
        text = (
            f'"""{name}: written by wpl-mbd new-model from {module} ({cls}); its physics until you change it.\n\n'
            + text[3:]
        )
    dst = root / "wpl_mbd" / "components" / f"{name}.py"
    registry_file = root / "wpl_mbd" / "assembly" / "registry.py"
    reg = registry_file.read_text()
    if _REGISTRY_MARK not in reg:
        raise ScaffoldError(f"{registry_file}: the line {_REGISTRY_MARK.strip()!r} of BUILTIN is missing")
    dst.write_text(text)
    registry_file.write_text(
        reg.replace(
            _REGISTRY_MARK, f'    ("python", "{name}"): "wpl_mbd.components.{name}:{new_cls}",\n' + _REGISTRY_MARK
        )
    )
    importlib.invalidate_caches()
    return [dst, registry_file]


# ----------------------------------------------------------------------------- system file and test


_FEEDS = {
    **{f"pos_{a}_m": f"robot.pos_{a}_m" for a in "xyz"},
    **{f"vel_{a}_m_per_s": f"robot.vel_{a}_m_per_s" for a in "xyz"},
    "iteration": "controller.iteration",
    "learning": "controller.learning",
}


def _system_file(name: str, source: str, kind: str, ports) -> str:
    inputs, outputs, params = ports
    forces = [f"force_{a}_N" for a in "xyz"]
    if not set(forces) <= set(outputs):
        raise ScaffoldError(
            f"--from = {source!r}: new-model writes human models (outputs {forces}); {source} has outputs {outputs}"
        )
    unwired = [n for n, required in inputs if n not in _FEEDS and required]
    if unwired:
        raise ScaffoldError(f"--from = {source!r}: inputs {unwired} have no source in the paper's simulation")
    shown = ", ".join(f"{k} = {v!r}" for k, v in params if not k.startswith(("path_", "plane_")))
    lines = [
        f"# {name}: written by `wpl-mbd new-model {name} --from {source} --kind {kind}`. The paper's simulation",
        "# (Section IV: the proposed controller, an ideal robot) with the new model as the human; the path",
        f"# parameters of the model are bound from the scenario. Run: wpl-mbd simulate models/systems/{name}.toml",
        "",
        "[system]",
        f'name = "{name}"',
        f'description = "Section IV with the human model {name} ({kind}, from {source})"',
        'scenario = "../paper-sim.toml"',
        'method = "proposed"',
        "step_s = 0.04",
        "iterations = 3",
        "",
        "[components.controller]",
        'kind = "python"',
        'model = "controller"',
        "",
        "[components.robot]",
        'kind = "python"',
        'model = "ideal_robot"',
        "",
        "[components.human]",
        f'kind = "{kind}"',
        f'model = "{name}"',
        f"# parameters = {{ {shown} }}   # the declared defaults",
        "",
        "[[connections]]",
        'from = "controller.ref_pos_{axis}_m"',
        'to = "robot.ref_pos_{axis}_m"',
        "",
        "[[connections]]",
        'from = "controller.ref_vel_{axis}_m_per_s"',
        'to = "robot.ref_vel_{axis}_m_per_s"',
        "",
        "[[connections]]",
        'from = "robot.pos_{axis}_m"',
        'to = "controller.pos_{axis}_m"',
        "",
        "[[connections]]",
        'from = "human.force_{axis}_N"',
        'to = "controller.force_{axis}_N"',
    ]
    for n, _ in inputs:
        if n in _FEEDS:
            lines += ["", "[[connections]]", f'from = "{_FEEDS[n]}"', f'to = "human.{n}"']
    return "\n".join(lines) + "\n"


_SPRING_FORM = '''def expected_force(p, pos):
    """The closed form of the model, from the parameters p and the hand position pos (m).
    As written by new-model: {source}'s Eq. 4, F = K_h (X_h - X), X_h the path point at the robot's x."""
    s = min(max(pos[0], p["path_x_start_m"]), p["path_x_end_m"])
    y = p["path_offset_m"] + p["path_amplitude_m"] * math.sin(p["path_omega_rad_per_m"] * s + p["path_phase_rad"])
    return [p["stiffness_N_per_m"] * (t - x) for t, x in zip((s, y, p["plane_z_m"]), pos)]
'''
_NO_FORM = '''def expected_force(p, pos):
    """The closed form of the model's force at a still hand position pos (m), from the parameters p."""
    pytest.skip("{source} has no closed form written by new-model: write the one of {name} here")
'''

_TEST = '''"""{name} ({kind} model): written by `wpl-mbd new-model {name} --from {source} --kind {kind}`.

Change ``expected_force`` with the physics (it is {source}'s until then) and add tests of your own."""

import math

import numpy as np
import pytest

from wpl_mbd.assembly import load_system, registry, scenario_bindings
from wpl_mbd.config import load_scenario, models_dir

KIND, MODEL = "{kind}", "{name}"
SYSTEM = models_dir() / "systems" / "{name}.toml"
PARAMETERS = {parameters}  # set by the test; the others: declared defaults and the scenario's path


{expected}

def test_builds_validates_and_declares_its_ports():
    if KIND == "fmu":
        from fmpy.validation import validate_fmu

        from wpl_mbd.fmu_build import build_fmus

        assert validate_fmu(str(build_fmus([MODEL], werror=True)[MODEL])) == []
    desc = registry.describe(KIND, MODEL)
    assert {{f"force_{{a}}_N" for a in "xyz"}} <= set(desc.output_names)
    assert set(PARAMETERS) <= {{p.name for p in desc.parameters}}


def test_force_is_the_closed_form():
    scenario = load_scenario("paper-sim")
    bindings = scenario_bindings(scenario)
    ctx = registry.BuildContext("<test>", models_dir(), scenario)
    comp = registry.build_component("human", KIND, MODEL, PARAMETERS, bindings, ctx)
    declared = {{p.name: p.start for p in registry.describe(KIND, MODEL).parameters}}
    p = {{**declared, **{{k: v for k, v in bindings.items() if k in declared}}, **PARAMETERS}}
    comp.initialize(0.0)
    rng = np.random.default_rng(1)
    for i, pos in enumerate(np.column_stack([rng.uniform(-0.8, 0.0, 20), rng.uniform(0.1, 0.8, 20),
                                             rng.uniform(-0.05, 0.05, 20)])):
        comp.set_inputs({{"pos_x_m": pos[0], "pos_y_m": pos[1], "pos_z_m": pos[2]}})
        out = comp.get_outputs()
        assert [out[f"force_{{a}}_N"] for a in "xyz"] == pytest.approx(expected_force(p, pos), rel=1e-12, abs=1e-12)
        comp.do_step(i * 0.04, 0.04)
    comp.terminate()


def test_runs_in_its_system_file():
    run = load_system(SYSTEM, iterations=1).run()
    assert run.error is None and len(run.records) == 1
    assert np.all(np.isfinite(run.recorder["human.force_y_N"]))
'''


def _test_file(name: str, source: str, kind: str) -> str:
    spring = source == "spring_human"
    expected = (_SPRING_FORM if spring else _NO_FORM).format(source=source, name=name)
    parameters = '{"stiffness_N_per_m": 37.0}' if spring else "{}"
    return _TEST.format(name=name, source=source, kind=kind, expected=expected, parameters=parameters)
