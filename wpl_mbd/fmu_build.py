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

A shared install whose ``fmus/build`` the user cannot write (a read-only or root-owned checkout)
still runs: up-to-date FMUs there are used as they are, and the others are built into the user's
own folder (:func:`user_build_dir`: ``$XDG_CACHE_HOME/wpl-mbd/fmus-build``, else
``~/.cache/wpl-mbd/fmus-build``), created with mode 0700 and checked before use like the FMU cache
(a folder of the user's, not a link, no access for group or others, inside folders only the user
or root can change). When that is not possible either the error names both folders and the way
out (``wpl-mbd build-fmus --out DIR``).
"""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import stat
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


def user_build_dir() -> Path:
    """The per-user build folder: ``$XDG_CACHE_HOME/wpl-mbd/fmus-build`` (an absolute XDG_CACHE_HOME), else
    ``~/.cache/wpl-mbd/fmus-build`` (not created here)."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if os.path.isabs(xdg):
        return Path(xdg) / "wpl-mbd" / "fmus-build"
    try:
        home = Path.home()
    except RuntimeError:
        home = Path()
    if not home.is_absolute():
        raise BuildError(
            f"{BUILD_DIR} is not writable and there is no home folder for a build folder of your own; "
            "set XDG_CACHE_HOME, or build them with `wpl-mbd build-fmus --out DIR`"
        )
    return home / ".cache" / "wpl-mbd" / "fmus-build"


def writable(folder: Path) -> bool:
    """True when a file can be created in ``folder`` (made first if missing): a real write, not the mode
    bits (root writes through those; a read-only file system stops it)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".write-probe-")
    except OSError:
        return False
    os.close(fd)
    os.unlink(probe)
    return True


def _private_problem(folder: Path) -> str | None:
    """Why ``folder`` (which exists) is not a safe private build folder, or None."""
    euid = os.geteuid()
    st = os.lstat(folder)
    if stat.S_ISLNK(st.st_mode):
        return "is a symbolic link"
    if not stat.S_ISDIR(st.st_mode):
        return "is not a folder"
    if st.st_uid != euid:
        return f"is owned by uid {st.st_uid}, not by you (uid {euid})"
    if st.st_mode & 0o077:
        return f"has mode {stat.S_IMODE(st.st_mode):#o}, open to group or others"
    here = Path(os.path.realpath(folder.parent))
    for p in (here, *here.parents):
        pst = os.stat(p)
        if pst.st_uid not in (0, euid):
            return f"is inside {p}, owned by uid {pst.st_uid}, who could replace it"
        if pst.st_mode & 0o022 and not pst.st_mode & stat.S_ISVTX:
            return f"is inside {p}, writable by group or others (mode {stat.S_IMODE(pst.st_mode):#o}, no sticky bit)"
    return None


def default_build_dir() -> Path:
    """``fmus/build`` when it can be written, else :func:`user_build_dir` (created 0700 and checked);
    BuildError (one line, both folders and the way out) when neither can be used."""
    if writable(BUILD_DIR):
        return BUILD_DIR
    folder = user_build_dir()
    way_out = "or build them with `wpl-mbd build-fmus --out DIR` and name DIR/<model>.fmu in the system file"
    try:
        missing = [p for p in (folder, *folder.parents) if not os.path.lexists(p)]
        for p in reversed(missing):
            os.mkdir(p, 0o700)
            os.chmod(p, 0o700)  # whatever the umask
        problem = _private_problem(folder)
    except OSError as e:
        problem = f"cannot be created or read: {e.strerror or e}"
    if problem is None and not writable(folder):
        problem = "is not writable"
    if problem is not None:
        raise BuildError(
            f"cannot build FMUs: {BUILD_DIR} is not writable and your build folder {folder} {problem}; "
            f"allowed: a folder of your own with mode 0700 (set XDG_CACHE_HOME to move it), {way_out}"
        )
    return folder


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

    An FMU is rebuilt only when a source is newer than the ``.fmu`` (or ``force``). Without
    ``out_dir``, FMUs up to date in ``fmus/build`` are used even when it is not writable; the others
    are built into :func:`default_build_dir` (``fmus/build``, or the user's own folder when that
    cannot be written). Compiler warnings are issued as :class:`CompilerWarning`, or fail the build
    with ``werror``. Returns {name: path of the .fmu}. Raises BuildError (no compiler, compile error,
    no folder to build into) and ConfigError (an invalid model.toml, naming the file and key).
    """
    names = model_names() if names is None else tuple(names)
    if out_dir is None and not force and all(_up_to_date(n, BUILD_DIR / f"{n}.fmu") for n in names):
        return {n: BUILD_DIR / f"{n}.fmu" for n in names}  # read only: a shared install's builds
    out = Path(out_dir) if out_dir is not None else default_build_dir()
    result = {}
    with _lock(out):
        for name in names:
            target = out / f"{name}.fmu"
            result[name] = target if not force and _up_to_date(name, target) else _build_one(name, out, werror)
    return result


def ensure_fmu(name: str) -> Path:
    """Path of the built FMU ``name`` (``fmus/build``, or the user's build folder: :func:`build_fmus`),
    building it first if missing or stale."""
    return build_fmus([name])[name]
