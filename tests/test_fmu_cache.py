"""The private FMU extraction cache (wpl_mbd/components/fmu_cache.py): what another user (or anything
else) plants in it is refused or replaced, never loaded.

"Never loaded" is shown with a planted shared library whose constructor writes a marker file: the
marker must not appear, while the real FMU still simulates with the outputs of a run from a
clean cache. A foreign owner is made with chown (uid 65534): as root; as another user those
cases are skipped.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import multiprocessing
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

import wpl_mbd.components.fmu as fmu_module
from wpl_mbd.components import fmu_cache
from wpl_mbd.components.fmu import FmuComponent
from wpl_mbd.components.fmu_isolated import IsolatedFmu
from wpl_mbd.errors import ComponentError
from wpl_mbd.fmu_build import compile_shared_library, ensure_fmu, platform_binary

PLAT, EXT = platform_binary()
LIBRARY = f"binaries/{PLAT}/spring_human{EXT}"  # the FMU's binary, in an entry's fmu/
OTHER_UID = 65534
ME = os.geteuid()
needs_root = pytest.mark.skipif(ME != 0, reason="giving a file to another uid (chown) needs root")
ALLOWED_ROOT = "allowed: a folder of your own with mode 0700 (or set WPL_MBD_FMU_CACHE to another folder)"

PLANTED_C = r"""
#include <stdio.h>
#include <unistd.h>
__attribute__((constructor)) static void planted(void) {
    FILE *f = fopen("%s", "a");
    if (f) { fprintf(f, "code ran as uid %%d\n", (int)getuid()); fclose(f); }
}
"""


# ----------------------------------------------------------------------------- the FMUs and the plant


@pytest.fixture(scope="module")
def binary_fmu():
    """spring_human as the project builds it: its binary and its sources."""
    return ensure_fmu("spring_human")


@pytest.fixture(scope="module")
def source_fmu(binary_fmu, tmp_path_factory):
    """The same FMU without binaries/: the cache compiles it."""
    path = tmp_path_factory.mktemp("source-only") / "spring_human.fmu"
    with zipfile.ZipFile(binary_fmu) as zin, zipfile.ZipFile(path, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item.filename))
    return path


@dataclass(frozen=True)
class Plant:
    """A shared library whose constructor appends "code ran as uid N" to ``marker`` wherever it is loaded."""

    lib: Path
    marker: Path

    @contextlib.contextmanager
    def never_loaded(self, case: str) -> Iterator[None]:
        """Fail (this one line, over any other error) when the library was loaded in the block."""
        try:
            yield
        finally:
            if self.marker.exists():
                pytest.fail(f"{case}: the planted {self.lib} was loaded: {self.marker.read_text().strip()}")


@pytest.fixture(scope="module")
def planted_library(tmp_path_factory):
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    folder = tmp_path_factory.mktemp("plant")
    marker = folder / "marker"
    source = folder / "planted.c"
    source.write_text(PLANTED_C % marker)
    lib = compile_shared_library([source], [], folder / f"planted{EXT}")
    # the plant works: loaded, it writes the marker (so its absence below means it was not loaded)
    subprocess.run([sys.executable, "-c", "import ctypes, sys; ctypes.CDLL(sys.argv[1])", str(lib)], check=True)
    assert marker.read_text() == f"code ran as uid {os.getuid()}\n"
    return Plant(lib, marker)


@pytest.fixture
def plant(planted_library):
    """The planted library, its marker absent at the start of each test."""
    planted_library.marker.unlink(missing_ok=True)
    return planted_library


def simulate(component) -> list[list[float]]:
    """20 steps of spring_human along a line; the outputs at every point."""
    component.initialize(0.0)
    rows = []
    for n in range(20):
        component.set_inputs({"pos_x_m": -0.3 + 0.03 * n, "pos_y_m": 0.2 - 0.01 * n, "pos_z_m": 0.0})
        rows.append(list(component.get_outputs().values()))
        component.do_step(n * 0.01, 0.01)
    component.terminate()
    return rows


@pytest.fixture(scope="module")
def reference(binary_fmu, source_fmu, tmp_path_factory):
    """{fmu: outputs} of runs from a clean cache (a fresh root each)."""
    out = {}
    for fmu in (binary_fmu, source_fmu):
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("WPL_MBD_FMU_CACHE", str(tmp_path_factory.mktemp("clean") / "cache"))
            mp.setattr(fmu_module, "_infos", {})
            out[fmu] = simulate(FmuComponent("human", fmu))
    assert out[binary_fmu] == out[source_fmu]  # compiled by the cache or shipped: the same model
    assert any(any(v != 0.0 for v in row) for row in out[binary_fmu])  # a run that shows something
    return out


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache root (not created yet) for one test, also for the processes it starts."""
    root = tmp_path / "cache"
    monkeypatch.setenv("WPL_MBD_FMU_CACHE", str(root))
    monkeypatch.setattr(fmu_module, "_infos", {})
    return root


def digest_of(fmu: Path) -> str:
    return hashlib.sha256(fmu.read_bytes()).hexdigest()


def genuine_entry(fmu: Path, folder: Path) -> Path:
    """An entry of ``fmu`` made by the cache itself in the scratch root ``folder`` (to copy and tamper with)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("WPL_MBD_FMU_CACHE", str(folder))
        mp.setattr(fmu_module, "_infos", {})
        unzip_dir = fmu_module.load_fmu(fmu).unzip_dir
    assert unzip_dir == folder / digest_of(fmu) / "fmu"
    return unzip_dir.parent


def chown_tree(path: Path, uid: int) -> None:
    os.chown(path, uid, uid, follow_symlinks=False)
    for p in path.rglob("*"):
        os.chown(p, uid, uid, follow_symlinks=False)


def rewrite_manifest(entry: Path, change: Callable[[dict], None]) -> None:
    manifest = json.loads((entry / "manifest.json").read_text())
    change(manifest)
    (entry / "manifest.json").write_text(json.dumps(manifest))


def assert_trusted_entry(root: Path, fmu: Path) -> None:
    """``root`` holds the lock and one entry of ``fmu``: ours, 0700, the FMU's files (and the compiled binary)."""
    digest = digest_of(fmu)
    listing = sorted(os.listdir(root))
    assert listing == [".lock", digest], f"{root} holds {listing}; allowed: ['.lock', '{digest}']"
    entry = root / digest
    st = os.lstat(entry)
    assert stat.S_ISDIR(st.st_mode) and st.st_uid == ME and stat.S_IMODE(st.st_mode) == 0o700, (
        f"{entry}: mode {st.st_mode:#o}, uid {st.st_uid}; allowed: a folder of uid {ME} with mode 0700"
    )
    with zipfile.ZipFile(fmu) as zf:
        expected = {n: hashlib.sha256(zf.read(n)).hexdigest() for n in zf.namelist() if not n.endswith("/")}
    manifest = json.loads((entry / "manifest.json").read_text())
    assert manifest["fmu_sha256"] == digest and manifest["files"] == expected, (
        f"{entry}/manifest.json does not list {fmu} (its SHA-256 and its members' hashes)"
    )
    built = set() if LIBRARY in expected else {LIBRARY}
    assert set(manifest["built"]) == built, f"{entry}/manifest.json: built {manifest['built']}; allowed: {built}"
    on_disk = {
        p.relative_to(entry / "fmu").as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in (entry / "fmu").rglob("*")
        if p.is_file()
    }
    assert on_disk == {**expected, **manifest["built"]}, f"{entry}/fmu differs from its manifest"


# ----------------------------------------------------------------------------- the layout


def test_an_entry_holds_the_fmu_its_compiled_binary_and_their_hashes(cache, source_fmu, reference):
    rows = simulate(c := FmuComponent("human", source_fmu))
    assert rows == reference[source_fmu]
    digest = digest_of(source_fmu)
    assert len(digest) == 64 and c.info.digest == digest  # the whole SHA-256, not a prefix
    assert c.info.unzip_dir == cache / digest / "fmu"
    assert_trusted_entry(cache, source_fmu)
    assert stat.S_IMODE(os.lstat(cache).st_mode) == 0o700


def test_default_root_is_per_user_xdg_cache_home_then_home(tmp_path, monkeypatch):
    monkeypatch.delenv("WPL_MBD_FMU_CACHE", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert fmu_cache.cache_root() == tmp_path / "xdg" / "wpl-mbd" / "fmu"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")  # the XDG specification: ignored
    assert fmu_cache.cache_root() == tmp_path / "home" / ".cache" / "wpl-mbd" / "fmu"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert fmu_cache.cache_root() == tmp_path / "home" / ".cache" / "wpl-mbd" / "fmu"
    monkeypatch.setenv("WPL_MBD_FMU_CACHE", str(tmp_path / "override"))
    assert fmu_cache.cache_root() == tmp_path / "override"


def test_default_root_is_created_0700_whatever_the_umask(tmp_path, monkeypatch, source_fmu, reference):
    monkeypatch.delenv("WPL_MBD_FMU_CACHE", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setattr(fmu_module, "_infos", {})
    previous = os.umask(0)  # a mkdir (or the compiler) without an explicit mode gives 0777
    try:
        rows = simulate(FmuComponent("human", source_fmu))
    finally:
        os.umask(previous)
    assert rows == reference[source_fmu]
    root = tmp_path / "home" / ".cache" / "wpl-mbd" / "fmu"
    assert stat.S_IMODE(os.lstat(root).st_mode) == 0o700
    assert_trusted_entry(root, source_fmu)
    inside = [p for p in (root / digest_of(source_fmu)).rglob("*") if os.lstat(p).st_mode & 0o022]
    assert inside == []  # nothing in the entry writable by group or others, the compiled binary neither


# ----------------------------------------------------------------------------- planted entries


def _evil_binary(e: Path, lib: Path) -> None:
    shutil.copy(lib, e / "fmu" / LIBRARY)


def _plant_owner(e, lib):
    _evil_binary(e, lib)
    chown_tree(e, OTHER_UID)


def _plant_file_owner(e, lib):  # the genuine binary, owned by someone else (who could change it later)
    os.chown(e / "fmu" / LIBRARY, OTHER_UID, OTHER_UID)


def _plant_entry_mode(mode):
    def plant(e, lib):
        _evil_binary(e, lib)
        os.chmod(e, mode)

    return plant


def _plant_writable_binary(e, lib):
    _evil_binary(e, lib)
    os.chmod(e / "fmu" / LIBRARY, 0o666)


def _plant_extra_library(e, lib):
    shutil.copy(lib, e / "fmu" / f"binaries/{PLAT}/libplanted{EXT}")


def _plant_model_description(e, lib):  # another model identifier, and its library beside the real one
    md = e / "fmu" / "modelDescription.xml"
    md.write_text(md.read_text().replace('modelIdentifier="spring_human"', 'modelIdentifier="planted"'))
    shutil.copy(lib, e / "fmu" / f"binaries/{PLAT}/planted{EXT}")


def _plant_symlinked_binary(e, lib):
    (e / "fmu" / LIBRARY).unlink()
    (e / "fmu" / LIBRARY).symlink_to(lib)


def _plant_forged_manifest(e, lib):
    _evil_binary(e, lib)
    rewrite_manifest(e, lambda m: m["files"].update({LIBRARY: hashlib.sha256(lib.read_bytes()).hexdigest()}))


def _plant_forged_built(e, lib):
    extra = f"binaries/{PLAT}/libplanted{EXT}"
    shutil.copy(lib, e / "fmu" / extra)
    rewrite_manifest(e, lambda m: m["built"].update({extra: hashlib.sha256(lib.read_bytes()).hexdigest()}))


def _plant_no_manifest(e, lib):  # an extraction at the entry's name without its manifest
    (e / "manifest.json").unlink()
    _evil_binary(e, lib)


def _plant_old_layout(e, lib):  # what the old shared cache trusted: the FMU's files with modelDescription.xml on top
    for p in (e / "fmu").iterdir():
        p.rename(e / p.name)
    (e / "fmu").rmdir()
    (e / "manifest.json").unlink()
    shutil.copy(lib, e / LIBRARY)


HASH = "[0-9a-f]{64}"
PLANTS = {
    "foreign owner": (_plant_owner, rf"the folder is owned by uid 65534, not by you \(uid {ME}\)"),
    "foreign owner of the genuine binary": (
        _plant_file_owner,
        rf"fmu/{re.escape(LIBRARY)} is owned by uid 65534, not by you \(uid {ME}\)",
    ),
    "entry 0777": (_plant_entry_mode(0o777), r"the folder has mode 0o777, open to group or others; allowed: 0700"),
    "entry 0750": (_plant_entry_mode(0o750), r"the folder has mode 0o750, open to group or others; allowed: 0700"),
    "writable binary": (
        _plant_writable_binary,
        rf"fmu/{re.escape(LIBRARY)} has mode 0o666, writable by group or others",
    ),
    "extra library": (
        _plant_extra_library,
        rf"it holds fmu/binaries/{PLAT}/libplanted{EXT}, which is neither in the FMU nor built from it",
    ),
    "changed binary": (_evil_binary, rf"fmu/{re.escape(LIBRARY)} has SHA-256 {HASH}, the FMU's is {HASH}"),
    "changed modelDescription.xml": (_plant_model_description, rf"fmu/modelDescription.xml has SHA-256 {HASH}"),
    "symlinked binary": (_plant_symlinked_binary, rf"fmu/{re.escape(LIBRARY)} is a symbolic link"),
    "forged manifest": (
        _plant_forged_manifest,
        r"manifest.json does not list the FMU's members with the SHA-256 of their content",
    ),
    "forged built file": (
        _plant_forged_built,
        rf"manifest.json lists the built files \['binaries/{PLAT}/libplanted{EXT}'\]; allowed: \[\]",
    ),
    "partial, no manifest": (_plant_no_manifest, r"it holds \['fmu'\]; allowed: \['fmu', 'manifest.json'\]"),
    "old shared-cache layout": (
        _plant_old_layout,
        r"it holds \['binaries', 'modelDescription.xml', 'sources'\]; allowed: \['fmu', 'manifest.json'\]",
    ),
}


def _load_planted(cache, fmu, caplog):
    """Load ``fmu`` through the cache; (outputs, the cache's warnings)."""
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="wpl_mbd.fmu_cache"):
        rows = simulate(FmuComponent("human", fmu))
    warnings = [
        r.getMessage() for r in caplog.records if r.name == "wpl_mbd.fmu_cache" and r.levelno >= logging.WARNING
    ]
    return rows, warnings


@pytest.mark.parametrize("how", [pytest.param(how, marks=needs_root) if "owner" in how else how for how in PLANTS])
def test_a_planted_entry_is_replaced_never_loaded(how, cache, tmp_path, binary_fmu, plant, reference, caplog):
    plant_it, problem = PLANTS[how]
    entry = cache / digest_of(binary_fmu)
    os.mkdir(cache, 0o700)
    shutil.copytree(genuine_entry(binary_fmu, tmp_path / "scratch"), entry, symlinks=True)
    plant_it(entry, plant.lib)
    with plant.never_loaded(how):
        rows, warnings = _load_planted(cache, binary_fmu, caplog)
    assert rows == reference[binary_fmu]
    assert len(warnings) == 1, warnings
    assert re.fullmatch(
        rf"FMU cache: entry {re.escape(str(entry))}: {problem}.*; removed, extracting {re.escape(str(binary_fmu))} again",
        warnings[0],
    ), warnings[0]
    assert_trusted_entry(cache, binary_fmu)
    fmu_module._infos.clear()  # a second load, as a new process would: the replaced entry is trusted as it is
    assert _load_planted(cache, binary_fmu, caplog) == (reference[binary_fmu], [])


def test_a_planted_symlink_entry_is_removed_not_followed(cache, tmp_path, binary_fmu, plant, reference, caplog):
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(genuine_entry(binary_fmu, tmp_path / "scratch"), elsewhere)
    _evil_binary(elsewhere, plant.lib)
    os.mkdir(cache, 0o700)
    entry = cache / digest_of(binary_fmu)
    entry.symlink_to(elsewhere)
    with plant.never_loaded("a symbolic link as the entry"):
        rows, warnings = _load_planted(cache, binary_fmu, caplog)
    assert rows == reference[binary_fmu]
    assert warnings == [
        f"FMU cache: entry {entry}: the folder is a symbolic link; removed, extracting {binary_fmu} again"
    ]
    assert_trusted_entry(cache, binary_fmu)
    assert (elsewhere / "fmu" / LIBRARY).read_bytes() == plant.lib.read_bytes()  # the link was removed, not its target


def test_a_changed_compiled_binary_is_replaced(cache, tmp_path, source_fmu, plant, reference, caplog):
    os.mkdir(cache, 0o700)
    entry = cache / digest_of(source_fmu)
    shutil.copytree(genuine_entry(source_fmu, tmp_path / "scratch"), entry)
    _evil_binary(entry, plant.lib)
    with plant.never_loaded("a changed compiled binary"):
        rows, warnings = _load_planted(cache, source_fmu, caplog)
    assert rows == reference[source_fmu]
    assert len(warnings) == 1 and re.search(
        rf": fmu/{re.escape(LIBRARY)} has SHA-256 {HASH}, the compiled one's is {HASH}; removed", warnings[0]
    ), warnings
    assert_trusted_entry(cache, source_fmu)


def test_an_isolated_fmu_checks_the_entry_again_in_its_child(cache, binary_fmu, plant, reference):
    """The entry is changed after the parent verified it: the child verifies it again before loading."""
    inner = FmuComponent("human", binary_fmu)
    _evil_binary(cache / digest_of(binary_fmu), plant.lib)
    with plant.never_loaded("an entry changed before the isolated child loads it"):
        rows = simulate(IsolatedFmu(inner))
    assert rows == reference[binary_fmu]
    assert_trusted_entry(cache, binary_fmu)


# ----------------------------------------------------------------------------- refused roots


def _root_with_plant(root: Path, fmu: Path, lib: Path, scratch: Path) -> None:
    os.mkdir(root, 0o700)
    entry = root / digest_of(fmu)
    shutil.copytree(genuine_entry(fmu, scratch), entry)
    _evil_binary(entry, lib)


def _refused(fmu: Path, plant: Plant | None = None) -> str:
    with contextlib.ExitStack() as stack:
        if plant is not None:
            stack.enter_context(plant.never_loaded("a refused root"))
        err = stack.enter_context(pytest.raises(ComponentError))
        FmuComponent("human", fmu).initialize(0.0)  # initialize: would load the library
    return str(err.value)


@pytest.mark.parametrize("mode", [0o777, 0o750, 0o701])
def test_a_root_open_to_group_or_others_is_refused(mode, cache, tmp_path, binary_fmu, plant):
    _root_with_plant(cache, binary_fmu, plant.lib, tmp_path / "scratch")
    os.chmod(cache, mode)
    before = sorted(p.relative_to(cache) for p in cache.rglob("*"))
    assert _refused(binary_fmu, plant) == (
        f"component 'human': FMU cache {cache}: has mode {mode:#o}, open to group or others; {ALLOWED_ROOT}"
    )
    assert sorted(p.relative_to(cache) for p in cache.rglob("*")) == before  # nothing in it touched


@needs_root
def test_a_root_of_another_owner_is_refused(cache, tmp_path, binary_fmu, plant):
    _root_with_plant(cache, binary_fmu, plant.lib, tmp_path / "scratch")
    chown_tree(cache, OTHER_UID)
    assert _refused(binary_fmu, plant) == (
        f"component 'human': FMU cache {cache}: is owned by uid 65534, not by you (uid {ME}); {ALLOWED_ROOT}"
    )


def test_a_symlink_root_is_refused(cache, tmp_path, binary_fmu, plant):
    target = tmp_path / "planted-root"
    _root_with_plant(target, binary_fmu, plant.lib, tmp_path / "scratch")  # a 0700 folder of ours, behind a link
    cache.symlink_to(target)
    assert _refused(binary_fmu, plant) == (
        f"component 'human': FMU cache {cache}: is a symbolic link (to {target}); {ALLOWED_ROOT}"
    )
    assert sorted(os.listdir(target)) == [digest_of(binary_fmu)]


def test_a_root_inside_a_folder_others_can_change_is_refused(tmp_path, monkeypatch, binary_fmu, reference):
    monkeypatch.setattr(fmu_module, "_infos", {})
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)  # anyone could rename the cache away and put their own in its place
    monkeypatch.setenv("WPL_MBD_FMU_CACHE", str(shared / "cache"))
    assert _refused(binary_fmu) == (
        f"component 'human': FMU cache {shared / 'cache'}: its folder {shared} is writable by group or others "
        "(mode 0o777, no sticky bit), so they could replace the cache; allowed: folders only you or root can "
        "change (or set WPL_MBD_FMU_CACHE to a folder of yours)"
    )
    assert not (shared / "cache").exists()
    os.chmod(shared, 0o1777)  # as /tmp: others cannot rename what is ours
    assert simulate(FmuComponent("human", binary_fmu)) == reference[binary_fmu]
    assert_trusted_entry(shared / "cache", binary_fmu)


@needs_root
def test_a_root_inside_a_folder_of_another_user_is_refused(tmp_path, monkeypatch, binary_fmu):
    monkeypatch.setattr(fmu_module, "_infos", {})
    theirs = tmp_path / "theirs"
    theirs.mkdir(0o755)
    os.chown(theirs, OTHER_UID, OTHER_UID)  # they could rename the cache away and put their own in its place
    monkeypatch.setenv("WPL_MBD_FMU_CACHE", str(theirs / "cache"))
    assert _refused(binary_fmu) == (
        f"component 'human': FMU cache {theirs / 'cache'}: its folder {theirs} is owned by uid 65534, who could "
        "replace the cache; allowed: folders only you or root can change (or set WPL_MBD_FMU_CACHE to a folder "
        "of yours)"
    )
    assert not (theirs / "cache").exists()


# ----------------------------------------------------------------------------- processes


def _load_in_process(fmu: str, barrier, results) -> None:
    """A child: wait for the other, load and simulate ``fmu``; send (folder, outputs, the cache's log)."""
    records: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record):
            records.append(record.getMessage())

    log = logging.getLogger("wpl_mbd.fmu_cache")
    log.addHandler(Keep())
    log.setLevel(logging.DEBUG)
    barrier.wait(timeout=600)  # only against a hang when the other child dies first
    component = FmuComponent("human", fmu)
    results.put((str(component.info.unzip_dir), simulate(component), records))


def test_two_processes_loading_into_an_empty_cache_both_succeed_with_one_entry(cache, source_fmu, reference):
    ctx = multiprocessing.get_context("spawn")
    barrier, results = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_load_in_process, args=(str(source_fmu), barrier, results)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    assert [p.exitcode for p in procs] == [0, 0]
    got = [results.get() for _ in procs]
    digest = digest_of(source_fmu)
    assert [folder for folder, _, _ in got] == [str(cache / digest / "fmu")] * 2
    assert [rows for _, rows, _ in got] == [reference[source_fmu]] * 2
    logs = [line for _, _, records in got for line in records]
    assert sum(line.startswith("FMU cache: extracting ") for line in logs) == 1, logs  # extracted and compiled once
    assert not any("removed" in line for line in logs), logs
    assert_trusted_entry(cache, source_fmu)  # one entry, no temporary folder left


KILLED = """
import os, signal, sys
from pathlib import Path
from wpl_mbd.components import fmu_cache

def die(folder):  # killed while compiling, after the archive was extracted
    os.kill(os.getpid(), signal.SIGKILL)

fmu_cache.extracted(fmu_cache.Archive.read(Path(sys.argv[1])), fmu_cache.Build((sys.argv[2],), die))
"""


def test_a_killed_extraction_is_never_used_and_its_leftover_is_removed(cache, source_fmu, reference):
    proc = subprocess.run([sys.executable, "-c", KILLED, str(source_fmu), LIBRARY], capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    left = [p for p in cache.iterdir() if p.name.startswith(".tmp-")]
    assert len(left) == 1 and (left[0] / "fmu" / "modelDescription.xml").is_file()
    assert not (left[0] / "manifest.json").exists() and not (cache / digest_of(source_fmu)).exists()
    assert simulate(FmuComponent("human", source_fmu)) == reference[source_fmu]
    assert_trusted_entry(cache, source_fmu)  # the leftover is gone


def test_a_member_outside_the_fmu_folder_is_refused(cache, tmp_path, binary_fmu):
    bad = tmp_path / "bad.fmu"
    with zipfile.ZipFile(binary_fmu) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, zin.read(item.filename))
        zout.writestr("../escape.txt", "outside")
    with pytest.raises(fmu_cache.CacheError) as err:
        fmu_cache.Archive.read(bad)
    assert str(err.value) == (
        f"FMU {bad}: member '../escape.txt' points outside the FMU's folder; allowed: relative paths without '..'"
    )
