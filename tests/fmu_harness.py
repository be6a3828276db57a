"""Shared helpers for FMU tests: drive an FMU with fmpy (:class:`Slave`, :func:`run`) or with a
C host that loads the binary without Python (:data:`HOST_C`, :func:`build_host`, :func:`run_host`).

Import them in a test module (``from fmu_harness import Slave, run``); the fixtures ``fmus``
(every FMU of ``fmus/``, built with ``-Werror``) and ``host`` are in ``conftest.py``.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from wpl_mbd.fmu_build import fmi_include_dir


class Slave:
    """An FMU driven by fmpy's FMU2Slave: set inputs, read outputs, step (the master's order)."""

    def __init__(self, path, params=None, inputs=None, t0=0.0):
        self.md = read_model_description(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.dir = extract(path)
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName="test",
        )
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        for name, value in (params or {}).items():
            v = self.vars[name]
            if v.type == "Real":
                self.fmu.setReal([v.valueReference], [float(value)])
            else:
                self.fmu.setInteger([v.valueReference], [int(value)])
        if inputs:
            self.set(inputs)
        self.fmu.exitInitializationMode()

    def set(self, values):
        self.fmu.setReal([self.vars[n].valueReference for n in values], [float(v) for v in values.values()])

    def get(self, names):
        return self.fmu.getReal([self.vars[n].valueReference for n in names])

    def step(self, t, h):
        self.fmu.doStep(t, h)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def run(path, params, inputs_at, outputs, n, h, t0=0.0):
    """Outputs (n + 1 rows) at t0 + i h; ``inputs_at(t)`` gives the inputs set at each point first."""
    s = Slave(path, params, inputs_at(t0), t0)
    rows = []
    for i in range(n + 1):
        t = t0 + i * h
        s.set(inputs_at(t))
        rows.append(s.get(outputs))
        if i < n:
            s.step(t, h)
    s.close()
    return np.array(rows)


HOST_C = r"""
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "[%s %d %s] ", name, (int)status, category);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }
#define CHECK(call) if ((call) != fmi2OK) { fprintf(stderr, "failed: %s\n", #call); return 3; }

/* usage: host lib.so guid steps h [p:vr=value | i:vr=value | u:vr=value | y:vr]... */
int main(int argc, char **argv) {
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference pvr[64], ivr[64], uvr[64], yvr[64];
    fmi2Real pval[64], uval[64], y[64];
    fmi2Integer ival[64];
    int np = 0, ni = 0, nu = 0, ny = 0, k, steps = atoi(argv[3]);
    double h = atof(argv[4]), t = 0.0;
    fmi2Component c;
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 1; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2SetInteger) LOAD(fmi2GetReal)
    LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
    for (k = 5; k < argc; k++) {
        char kind = argv[k][0];
        unsigned vr = (unsigned)strtoul(argv[k] + 2, NULL, 10);
        const char *eq = strchr(argv[k], '=');
        if (kind == 'p') { pvr[np] = vr; pval[np++] = atof(eq + 1); }
        if (kind == 'i') { ivr[ni] = vr; ival[ni++] = atoi(eq + 1); }
        if (kind == 'u') { uvr[nu] = vr; uval[nu++] = atof(eq + 1); }
        if (kind == 'y') { yvr[ny++] = vr; }
    }
    c = fmi2Instantiate("host", fmi2CoSimulation, argv[2], "file:///tmp", &cb, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 4; }
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0))
    CHECK(fmi2EnterInitializationMode(c))
    CHECK(fmi2SetReal(c, pvr, np, pval))
    CHECK(fmi2SetInteger(c, ivr, ni, ival))
    CHECK(fmi2SetReal(c, uvr, nu, uval))
    CHECK(fmi2ExitInitializationMode(c))
    for (k = 0; k < steps; k++) {
        int j;
        CHECK(fmi2SetReal(c, uvr, nu, uval))
        CHECK(fmi2DoStep(c, t, h, fmi2True))
        t = (k + 1) * h;
        CHECK(fmi2GetReal(c, yvr, ny, y))
        printf("%.17g", t);
        for (j = 0; j < ny; j++) printf(" %.17g", y[j]);
        printf("\n");
    }
    CHECK(fmi2Terminate(c))
    fmi2FreeInstance(c);
    dlclose(lib);
    return 0;
}
"""


def build_host(d: Path) -> Path:
    """Compile HOST_C into ``d/host`` (skips the test without a C compiler); returns ``d``."""
    (d / "host.c").write_text(HOST_C)
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    subprocess.run(
        [cc, "-O1", f"-I{fmi_include_dir()}", "-o", str(d / "host"), str(d / "host.c"), "-ldl"],
        check=True,
        capture_output=True,
    )
    return d


def run_host(host, fmu, args, steps=100, h=1e-3):
    """Run the C host on the extracted FMU; returns (md, rows of [t, outputs...])."""
    md = read_model_description(str(fmu))
    name = md.coSimulation.modelIdentifier
    unzip = host / name
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    argv = [str(host / "host"), str(unzip / "binaries" / "linux64" / f"{name}.so"), md.guid, str(steps), repr(h)]
    for kind, name_, value in args:
        argv.append(f"{kind}:{vr[name_]}" + ("" if value is None else f"={value!r}"))
    proc = subprocess.run(argv, capture_output=True, text=True, env={})
    assert proc.returncode == 0, proc.stderr
    return np.array([[float(v) for v in line.split()] for line in proc.stdout.splitlines()])
