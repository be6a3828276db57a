"""Build the wpl-mbd FMUs (FMI 2.0 co-simulation) from the C sources in ``fmus/``.

Each ``fmus/<model>/`` holds ``model.toml`` (the one declaration of its variables), ``config.h``
(its state) and its C file; ``fmus/common/`` holds the shared FMI 2.0 API (``fmi2_cs.c``) and
helpers. A build generates ``modelDescription.xml``, ``fmu_variables.h`` and ``fmu_variables.c``
from ``model.toml`` (:mod:`wpl_mbd.fmu_declaration`), compiles the files of
``<CoSimulation><SourceFiles>`` with the system C compiler and :data:`WARNING_FLAGS` into
``binaries/<platform>/<model>.so`` (compiler warnings are shown as :class:`CompilerWarning`;
``werror=True`` makes them errors) and zips it with the model description and every source (the
generated ones and the FMI 2.0 headers included) under ``sources/``, so other tools can recompile
the FMU. Output: ``fmus/build/<model>.fmu`` (git-ignored, rebuilt when a source is newer).
"""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import subprocess
import tempfile
import warnings
import zipfile
from collections.abc import Iterable
from pathlib import Path

from wpl_mbd import fmu_declaration
from wpl_mbd.errors import BuildError

FMUS_DIR = Path(__file__).resolve().parents[1] / "fmus"
COMMON_DIR = FMUS_DIR / "common"
BUILD_DIR = FMUS_DIR / "build"

#: Compiler flags. ``-ffp-contract=off`` keeps a*b+c unfused, so spring_human's nearest-point
#: search gives the same bits as its Python twin; ``-fvisibility=hidden`` exports fmi2* only.
CFLAGS = ("-shared", "-fPIC", "-O2", "-ffp-contract=off", "-fvisibility=hidden")
FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: Warnings our FMUs compile with (shown, or errors with ``werror=True``).
WARNING_FLAGS = ("-Wall", "-Wextra")


class CompilerWarning(UserWarning):
    """The C compiler printed warnings while building an FMU (the text is the compiler's)."""


def fmi_include_dir() -> Path:
    """Directory of the FMI 2.0 headers bundled with fmpy."""
    import fmpy

    return Path(os.path.dirname(fmpy.__file__)) / "c-code"


def platform_binary() -> tuple[str, str]:
    """(FMI 2.0 platform folder, shared library extension) of this machine, e.g. ("linux64", ".so")."""
    import fmpy

    return fmpy.platform, fmpy.sharedLibraryExtension


def find_compiler() -> list[str]:
    """The C compiler command: ``$CC`` split like a shell would (``CC="gcc -m64"``), or ``cc``; BuildError if absent."""
    cc = os.environ.get("CC", "").strip() or "cc"
    try:
        words = shlex.split(cc)
    except ValueError as e:
        raise BuildError(f"CC = {cc!r}: cannot be split into a command: {e}") from None
    path = shutil.which(words[0])
    if path is None:
        source = f" (from CC = {cc!r})" if len(words) > 1 else ""
        raise BuildError(f"no C compiler: '{words[0]}'{source} is not on PATH (install gcc or clang, or set CC)")
    return [path, *words[1:]]


def compile_shared_library(
    sources: Iterable[Path], include_dirs: Iterable[Path], output: Path, extra_flags: Iterable[str] = ()
) -> Path:
    """Compile C ``sources`` into the shared library ``output``; raises BuildError quoting the compiler.

    Anything the compiler prints on success is issued as a :class:`CompilerWarning`."""
    cc = find_compiler()
    output.parent.mkdir(parents=True, exist_ok=True)
    cmd = [*cc, *CFLAGS, *extra_flags, *(f"-I{d}" for d in include_dirs), "-o", str(output), *map(str, sources), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as e:
        raise BuildError(f"cannot run the C compiler {' '.join(cc)}: {e}") from e
    if proc.returncode != 0:
        raise BuildError(
            f"compiling {output.name} failed (exit {proc.returncode}): {' '.join(cmd)}\n"
            f"{(proc.stdout + proc.stderr).strip()}"
        )
    text = (proc.stdout + proc.stderr).strip()
    if text:
        warnings.warn(f"compiling {output.name}: {text}", CompilerWarning, stacklevel=2)
    return output


def model_names() -> tuple[str, ...]:
    """Names of the FMUs in ``fmus/`` (folders with a model.toml)."""
    return tuple(sorted(p.parent.name for p in FMUS_DIR.glob(f"*/{fmu_declaration.DECLARATION}")))


def _inputs(name: str) -> list[Path]:
    """Every file a build of ``name`` depends on (this module and the generator last)."""
    files = [p for d in (FMUS_DIR / name, COMMON_DIR) for p in sorted(d.iterdir()) if p.is_file()]
    return files + [Path(fmu_declaration.__file__), Path(__file__)]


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


def _build_one(name: str, out_dir: Path, werror: bool = False) -> Path:
    model_dir = FMUS_DIR / name
    if not (model_dir / fmu_declaration.DECLARATION).is_file():
        raise BuildError(
            f"unknown FMU '{name}': no {model_dir / fmu_declaration.DECLARATION} (known: {', '.join(model_names())})"
        )
    return build_model_dir(model_dir, out_dir, werror)


def build_model_dir(model_dir: str | Path, out_dir: str | Path, werror: bool = False) -> Path:
    """Build the FMU of any folder with a ``model.toml`` (and ``fmus/common``) into ``out_dir``."""
    model_dir, out_dir = Path(model_dir), Path(out_dir)
    name = model_dir.name
    out_dir.mkdir(parents=True, exist_ok=True)
    decl = fmu_declaration.load_declaration(model_dir)
    plat, ext = platform_binary()
    with tempfile.TemporaryDirectory(dir=out_dir, prefix=f".{name}-") as tmp:
        root = Path(tmp)
        sources = root / "sources"
        sources.mkdir()
        for p in (model_dir, COMMON_DIR):
            for f in sorted(p.iterdir()):
                if f.is_file():
                    shutil.copy2(f, sources / f.name)
        for header in FMI2_HEADERS:
            shutil.copy2(fmi_include_dir() / header, sources / header)
        generated = fmu_declaration.write_generated(decl, sources)
        xml_path = generated.pop("modelDescription.xml")
        xml_path = xml_path.rename(root / "modelDescription.xml")
        library = root / "binaries" / plat / f"{name}{ext}"
        flags = (*WARNING_FLAGS, "-Werror") if werror else WARNING_FLAGS
        compile_shared_library([sources / f for f in decl.source_files], [fmi_include_dir(), sources], library, flags)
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


def build_fmus(
    names: Iterable[str] | None = None, out_dir: str | Path | None = None, force: bool = False, werror: bool = False
) -> dict[str, Path]:
    """Build the FMUs ``names`` (default: all in ``fmus/``) into ``out_dir`` (default ``fmus/build``).

    An FMU is rebuilt only when a source is newer than the ``.fmu`` (or ``force``). Compiler
    warnings are issued as :class:`CompilerWarning`, or fail the build with ``werror``.
    Returns {name: path of the .fmu}. Raises BuildError (no compiler, compile error) and
    ConfigError (an invalid model.toml, naming the file and key).
    """
    names = model_names() if names is None else tuple(names)
    out = Path(out_dir) if out_dir is not None else BUILD_DIR
    result = {}
    with _lock(out):
        for name in names:
            target = out / f"{name}.fmu"
            result[name] = target if not force and _up_to_date(name, target) else _build_one(name, out, werror)
    return result


def ensure_fmu(name: str) -> Path:
    """Path of the built FMU ``name`` in ``fmus/build``, building it first if missing or stale."""
    return build_fmus([name])[name]
