"""Pre-check of an FMU file before it is extracted and loaded: one line for each way it can be bad.

An FMU wpl-mbd runs is a zip archive (any tool's: directory entries, several platforms,
documentation and resources are fine) holding ``modelDescription.xml`` with
``fmiVersion="2.0"`` and a ``<CoSimulation>`` element that fmpy reads (FMI 2.0 schema), and
either a binary ``binaries/<platform>/<modelIdentifier><ext>`` for this machine or the source
files its ``<SourceFiles>`` lists under ``sources/``. The binary is loaded first in a child
process (with the rest of its platform folder, for libraries it depends on), so a truncated
or foreign library ends in a message, not a SIGBUS of the run.

Loading a library runs its code (its constructors, as the user): within :func:`without_native`
(``wpl-mbd check --no-native``, ``export-ssp``) the binary is never loaded and every check is
static: the zip, the model description (fmpy's schema validation), FMI 2.0 co-simulation, the
platform binary present (with the shared-library header of this platform and the names of the
FMI 2.0 functions in it) or its sources listed, and the parameters' start values within their
declared ranges. What a static check cannot see (a library that crashes or refuses its
parameters when run) is found only by running it: docs/components.md, "Untrusted FMUs".
"""

from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path, PurePosixPath

from ..errors import ComponentError, ConfigError, WplError

#: Functions every FMI 2.0 co-simulation binary exports (fmpy's FMU2Slave binds these).
REQUIRED_FUNCTIONS = (
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2Reset",
    "fmi2DoStep",
    "fmi2GetReal",
    "fmi2SetReal",
    "fmi2GetInteger",
    "fmi2SetInteger",
    "fmi2GetBoolean",
    "fmi2SetBoolean",
    "fmi2GetBooleanStatus",
)
LOAD_TIMEOUT_S = 60.0
_LOADER = """
import ctypes, sys
try:
    lib = ctypes.CDLL(sys.argv[1])
except OSError as e:
    print(e); sys.exit(3)
missing = [f for f in sys.argv[2:] if not hasattr(lib, f)]
if missing:
    print(", ".join(missing)); sys.exit(4)
"""


#: False within :func:`without_native`: no FMU library is loaded, in a child or here
_NATIVE: ContextVar[bool] = ContextVar("wpl_mbd_fmu_native", default=True)
#: the first bytes of a shared library, per extension (static check: the header, not the code)
_LIBRARY_MAGIC = {".so": (b"\x7fELF",), ".dylib": (b"\xcf\xfa\xed\xfe", b"\xca\xfe\xba\xbe"), ".dll": (b"MZ",)}


@contextmanager
def without_native() -> Iterator[None]:
    """Within: FMU files are checked statically only, and systems are built without running any
    FMU's code (no library loaded in a child, no initialisation probe): what ``wpl-mbd check
    --no-native`` and ``export-ssp`` use."""
    token = _NATIVE.set(False)
    try:
        yield
    finally:
        _NATIVE.reset(token)


def native_allowed() -> bool:
    """Whether FMU code may run here (False within :func:`without_native`)."""
    return _NATIVE.get()


class FmuFileError(ComponentError):
    """A bad FMU file: names the component and the file; ``problem`` says what is wrong with it."""

    def __init__(self, component: str, path: Path, problem: str) -> None:
        self.path, self.problem = Path(path), problem
        super().__init__(component, None, f"FMU {path} {problem}")


def _fail(component: str, path: Path, problem: str) -> FmuFileError:
    return FmuFileError(component, path, problem)


def _open_zip(path: Path, component: str) -> zipfile.ZipFile:
    if path.is_dir():
        raise _fail(component, path, "is a directory; expected an .fmu file (a zip archive)")
    if not path.is_file():
        raise _fail(component, path, "does not exist")
    size = path.stat().st_size
    if size == 0:
        raise _fail(component, path, "is empty (0 bytes); an FMU is a zip archive with modelDescription.xml")
    with path.open("rb") as fh:
        head = fh.read(8)
    try:
        zf = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        if head.startswith(b"PK"):
            raise _fail(
                component,
                path,
                f"is a truncated or damaged zip archive ({size} bytes: it starts like a zip "
                "but its central directory is missing)",
            ) from None
        raise _fail(component, path, f"is not a zip archive (an FMU is one; this file starts with {head!r})") from None
    try:
        bad = zf.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        zf.close()
        raise _fail(component, path, f"is a damaged zip archive: {exc}") from None
    except NotImplementedError as exc:  # e.g. Deflate64 from some archivers
        zf.close()
        raise _fail(component, path, f"uses a zip feature Python cannot read ({exc}); re-zip it with deflate") from None
    if bad is not None:
        zf.close()
        raise _fail(component, path, f"is a damaged zip archive: member {bad!r} fails its CRC check")
    return zf


def _model_description(zf: zipfile.ZipFile, path: Path, component: str) -> ET.Element:
    names = set(zf.namelist())
    if "modelDescription.xml" not in names:
        nested = sorted(n for n in names if n.endswith("modelDescription.xml"))
        where = f" (found {nested[0]!r}: zip the FMU's contents, not its folder)" if nested else ""
        raise _fail(component, path, f"has no modelDescription.xml at the top of the archive{where}")
    try:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    except ET.ParseError as exc:
        raise _fail(component, path, f"has a modelDescription.xml that is not well-formed XML: {exc}") from None
    if root.tag != "fmiModelDescription":
        raise _fail(
            component, path, f"has a modelDescription.xml whose root is <{root.tag}>, not <fmiModelDescription>"
        )
    version = root.get("fmiVersion")
    if version != "2.0":
        which = (
            "FMI 1.0"
            if version == "1.0"
            else f"FMI {version}"
            if version and version.startswith("3.")
            else f"fmiVersion {version!r}"
        )
        raise _fail(component, path, f'is an {which} FMU; wpl-mbd runs FMI 2.0 co-simulation FMUs (fmiVersion="2.0")')
    if root.find("CoSimulation") is None:
        what = (
            "model exchange only (a <ModelExchange> element"
            if root.find("ModelExchange") is not None
            else "neither co-simulation nor model exchange (no <CoSimulation> element"
        )
        raise _fail(component, path, f"is {what}, no <CoSimulation>); wpl-mbd runs FMI 2.0 co-simulation FMUs")
    return root


def _fmpy_reads(path: Path, component: str):
    """fmpy's model description of ``path``, validated against the FMI 2.0 schema."""
    from fmpy import read_model_description
    from fmpy.model_description import ValidationError

    try:
        return read_model_description(str(path))
    except ValidationError as exc:
        problems = list(exc.problems)
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise _fail(
            component, path, f"has a modelDescription.xml that breaks the FMI 2.0 schema: {problems[0]}{more}"
        ) from None
    except Exception as exc:  # fmpy raises bare Exception, ValueError, KeyError on bad attributes
        raise _fail(
            component, path, f"has a modelDescription.xml fmpy cannot read: {type(exc).__name__}: {exc}"
        ) from None


def _members(zf: zipfile.ZipFile) -> set[str]:
    return {str(PurePosixPath(n.replace("\\", "/"))) for n in zf.namelist() if not n.endswith("/")}


def _load_in_child(zf: zipfile.ZipFile, folder: str, library: str, path: Path, component: str) -> None:
    with tempfile.TemporaryDirectory(prefix="wpl_mbd_fmu_check_") as tmp:
        for info in zf.infolist():
            if info.filename.startswith(folder + "/") and not info.is_dir():
                zf.extract(info, tmp)
        try:
            proc = subprocess.run(
                [sys.executable, "-c", _LOADER, str(Path(tmp) / library), *REQUIRED_FUNCTIONS],
                capture_output=True,
                text=True,
                timeout=LOAD_TIMEOUT_S,
            )
        except subprocess.TimeoutExpired:
            raise _fail(
                component, path, f"has a library {library} that did not load within {LOAD_TIMEOUT_S:g} s"
            ) from None
    out = (proc.stdout.strip() or proc.stderr.strip()).replace(tmp + "/", "").splitlines()
    detail = out[-1] if out else ""
    if proc.returncode < 0:
        name = (
            signal.Signals(-proc.returncode).name
            if -proc.returncode in signal.valid_signals()
            else str(-proc.returncode)
        )
        raise _fail(
            component,
            path,
            f"has a library {library} that crashes the process loading it ({name}); "
            "is it truncated or built for another machine?",
        )
    if proc.returncode == 3:
        raise _fail(component, path, f"has a library {library} that does not load: {detail}")
    if proc.returncode == 4:
        raise _fail(component, path, f"has a library {library} without the FMI 2.0 functions {detail}")
    if proc.returncode != 0:
        raise _fail(component, path, f"has a library {library} whose loading failed (exit {proc.returncode}): {detail}")


def _static_library(zf: zipfile.ZipFile, library: str, ext: str, path: Path, component: str) -> None:
    """The library's header is this platform's and the FMI 2.0 functions' names are in it (nothing loaded)."""
    data = zf.read(library)
    magic = _LIBRARY_MAGIC.get(ext, ())
    if magic and not data.startswith(magic):
        raise _fail(
            component, path, f"has a library {library} that is not a shared library for this platform ({data[:4]!r})"
        )
    missing = [f for f in REQUIRED_FUNCTIONS if f.encode() + b"\0" not in data]
    if missing:
        raise _fail(component, path, f"has a library {library} without the FMI 2.0 functions {', '.join(missing)}")


def _parameter_ranges(md, path: Path, component: str) -> None:
    """Each parameter's start value within its declared min/max (the FMU's own declaration)."""
    for v in md.modelVariables:
        if v.causality != "parameter" or v.start is None or v.type not in ("Real", "Integer"):
            continue
        try:
            start = float(v.start)
            lo = None if v.min is None else float(v.min)
            hi = None if v.max is None else float(v.max)
        except (TypeError, ValueError):
            continue  # fmpy's validation speaks for values that are not numbers
        if (lo is not None and start < lo) or (hi is not None and start > hi):
            raise _fail(
                component,
                path,
                f"declares parameter {v.name} with start {v.start} outside its range [{v.min}, {v.max}]",
            )


def check_fmu_file(fmu: str | Path, component: str = "?", native: bool | None = None) -> str:
    """Raise ComponentError (one line naming the component and the file) unless ``fmu`` can be loaded.

    ``native`` (default: :func:`native_allowed`): load the binary in a child process, which runs
    its code; False: static checks only. Returns how the binary was checked (for ``check``)."""
    from wpl_mbd.fmu_build import platform_binary

    if native is None:
        native = native_allowed()
    path = Path(fmu)
    with _open_zip(path, component) as zf:
        root = _model_description(zf, path, component)
        md = _fmpy_reads(path, component)
        _parameter_ranges(md, path, component)
        cs = root.find("CoSimulation")
        assert cs is not None  # _model_description refuses a file without one
        identifier = cs.get("modelIdentifier")
        if not identifier:
            raise _fail(component, path, "has a <CoSimulation> element without a modelIdentifier")
        plat, ext = platform_binary()
        members = _members(zf)
        library = f"binaries/{plat}/{identifier}{ext}"
        if library in members:
            if not native:
                _static_library(zf, library, ext, path, component)
                return f"binary {library} present, not loaded (its header and FMI 2.0 function names checked)"
            _load_in_child(zf, f"binaries/{plat}", library, path, component)
            return f"binary {library} loaded in a child process (its code ran there)"
        sources = [name for f in cs.findall("SourceFiles/File") if (name := f.get("name"))]
        if not sources:
            shipped = sorted({m.split("/")[1] for m in members if m.startswith("binaries/") and m.count("/") >= 2})
            raise _fail(
                component,
                path,
                f"has no binary for {plat} ({library}) and no <SourceFiles> to compile; "
                f"binaries for: {shipped or 'none'}",
            )
        missing = [s for s in sources if str(PurePosixPath("sources", s)) not in members]
        if missing:
            raise _fail(
                component,
                path,
                f"has no binary for {plat} and its <SourceFiles> lists files that are not in sources/: {missing}",
            )
        return f"no binary for {plat}: compiled from its {len(sources)} listed source files when used"


def fmu_summary(fmu: str | Path, native: bool | None = None) -> str:
    """``wpl-mbd check FILE.fmu``: every check of :func:`check_fmu_file`, then one line on the FMU."""
    path = Path(fmu)
    try:
        how = check_fmu_file(path, "check", native)
    except FmuFileError as exc:  # the file is the subject here, not a component
        raise WplError(f"FMU {exc.path} {exc.problem}") from None
    md = _fmpy_reads(path, "check")
    count = {c: sum(v.causality == c for v in md.modelVariables) for c in ("input", "output", "parameter")}
    return (
        f"{path}: valid FMI 2.0 co-simulation FMU '{md.coSimulation.modelIdentifier}' ({count['input']} inputs, "
        f"{count['output']} outputs, {count['parameter']} parameters); {how}"
    )


def load_fmu_of(file: str, key: str, model: str, path: str | Path):
    """``load_fmu(path)`` for the system file ``file``: a bad FMU file is a ConfigError naming ``key`` = ``model``."""
    from .fmu import load_fmu

    parts = key.split(".")
    try:
        return load_fmu(path, parts[1] if len(parts) > 2 else "?")
    except FmuFileError as exc:
        raise ConfigError(file, key, model, f"FMU {exc.path} {exc.problem}") from None
