"""Build the wpl-mbd FMUs (FMI 2.0 co-simulation) from the C sources in ``fmus/``.

Each ``fmus/<model>/`` holds ``modelDescription.xml``, ``config.h`` and the model's C file;
``fmus/common/`` holds the shared FMI 2.0 API (``fmi2_cs.c``) and helpers. A build compiles
the files listed in ``<CoSimulation><SourceFiles>`` with the system C compiler into
``binaries/<platform>/<modelIdentifier>.so`` and zips it with the model description and every
source (plus the FMI 2.0 headers) under ``sources/``, so other tools can recompile the FMU.
Output: ``fmus/build/<model>.fmu`` (git-ignored, rebuilt when a source is newer).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Iterable

from wpl_mbd.errors import BuildError

FMUS_DIR = Path(__file__).resolve().parents[1] / "fmus"
COMMON_DIR = FMUS_DIR / "common"
BUILD_DIR = FMUS_DIR / "build"

#: Compiler flags. ``-ffp-contract=off`` keeps a*b+c unfused, so spring_human's nearest-point
#: search gives the same bits as its Python twin; ``-fvisibility=hidden`` exports fmi2* only.
CFLAGS = ("-shared", "-fPIC", "-O2", "-ffp-contract=off", "-fvisibility=hidden")
FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


def fmi_include_dir() -> Path:
    """Directory of the FMI 2.0 headers bundled with fmpy."""
    import fmpy

    return Path(os.path.dirname(fmpy.__file__)) / "c-code"


def platform_binary() -> tuple[str, str]:
    """(FMI 2.0 platform folder, shared library extension) of this machine, e.g. ("linux64", ".so")."""
    import fmpy

    return fmpy.platform, fmpy.sharedLibraryExtension


def find_compiler() -> str:
    """Path of the C compiler: ``$CC`` or ``cc``; raises BuildError if there is none."""
    cc = os.environ.get("CC", "cc")
    path = shutil.which(cc)
    if path is None:
        raise BuildError(f"no C compiler: '{cc}' is not on PATH (install gcc or clang, or set CC)")
    return path


def compile_shared_library(sources: Iterable[Path], include_dirs: Iterable[Path], output: Path) -> Path:
    """Compile C ``sources`` into the shared library ``output``; raises BuildError quoting the compiler."""
    cc = find_compiler()
    output.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, *CFLAGS, *(f"-I{d}" for d in include_dirs), "-o", str(output), *map(str, sources), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as e:
        raise BuildError(f"cannot run the C compiler {cc}: {e}") from e
    if proc.returncode != 0:
        raise BuildError(
            f"compiling {output.name} failed (exit {proc.returncode}): {' '.join(cmd)}\n"
            f"{(proc.stdout + proc.stderr).strip()}"
        )
    return output


def model_names() -> tuple[str, ...]:
    """Names of the FMUs in ``fmus/`` (folders with a modelDescription.xml)."""
    return tuple(sorted(p.parent.name for p in FMUS_DIR.glob("*/modelDescription.xml")))


def _read_build_info(xml_path: Path) -> tuple[str, list[str]]:
    """(modelIdentifier, source files) from the CoSimulation element of a model description."""
    cs = ET.parse(xml_path).getroot().find("CoSimulation")
    if cs is None:
        raise BuildError(f"{xml_path}: no <CoSimulation> element")
    files = [f.get("name") for f in cs.findall("SourceFiles/File")]
    if not files:
        raise BuildError(f"{xml_path}: <CoSimulation><SourceFiles> lists no files")
    return cs.get("modelIdentifier"), files


def _inputs(name: str) -> list[Path]:
    """Every file a build of ``name`` depends on."""
    files = [p for d in (FMUS_DIR / name, COMMON_DIR) for p in sorted(d.iterdir()) if p.is_file()]
    return files + [Path(__file__)]


@contextlib.contextmanager
def _lock(directory: Path):
    """Exclusive lock on ``directory`` (parallel test runs and workers build one at a time)."""
    directory.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # not POSIX: no locking
        yield
        return
    with open(directory / ".build.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _build_one(name: str, out_dir: Path) -> Path:
    model_dir = FMUS_DIR / name
    xml_path = model_dir / "modelDescription.xml"
    if not xml_path.is_file():
        raise BuildError(f"unknown FMU '{name}': no {xml_path} (known: {', '.join(model_names())})")
    identifier, source_files = _read_build_info(xml_path)
    plat, ext = platform_binary()
    with tempfile.TemporaryDirectory(dir=out_dir, prefix=f".{name}-") as tmp:
        root = Path(tmp)
        sources = root / "sources"
        sources.mkdir()
        for p in _inputs(name)[:-1]:
            if p.name != "modelDescription.xml":
                shutil.copy2(p, sources / p.name)
        for header in FMI2_HEADERS:
            shutil.copy2(fmi_include_dir() / header, sources / header)
        missing = [f for f in source_files if not (sources / f).is_file()]
        if missing:
            raise BuildError(f"{xml_path}: SourceFiles lists missing files {missing}")
        library = root / "binaries" / plat / f"{identifier}{ext}"
        compile_shared_library([sources / f for f in source_files], [fmi_include_dir(), sources], library)
        staged = out_dir / f".{name}.fmu.{os.getpid()}"
        with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.write(xml_path, "modelDescription.xml")
            zf.write(library, f"binaries/{plat}/{library.name}")
            for p in sorted(sources.iterdir()):
                zf.write(p, f"sources/{p.name}")
        target = out_dir / f"{name}.fmu"
        os.replace(staged, target)
    return target


def _up_to_date(name: str, target: Path) -> bool:
    if not target.is_file():
        return False
    built = target.stat().st_mtime
    return all(p.stat().st_mtime <= built for p in _inputs(name))


def build_fmus(names: Iterable[str] | None = None, out_dir: str | Path | None = None,
               force: bool = False) -> dict[str, Path]:
    """Build the FMUs ``names`` (default: all in ``fmus/``) into ``out_dir`` (default ``fmus/build``).

    An FMU is rebuilt only when a source is newer than the ``.fmu`` (or ``force``).
    Returns {name: path of the .fmu}. Raises BuildError (no compiler, compile error).
    """
    names = model_names() if names is None else tuple(names)
    out = Path(out_dir) if out_dir is not None else BUILD_DIR
    result = {}
    with _lock(out):
        for name in names:
            target = out / f"{name}.fmu"
            result[name] = target if not force and _up_to_date(name, target) else _build_one(name, out)
    return result


def ensure_fmu(name: str) -> Path:
    """Path of the built FMU ``name`` in ``fmus/build``, building it first if missing or stale."""
    return build_fmus([name])[name]
