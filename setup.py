"""Build the compiled core ``pysph_frac._core`` from ``ext/_core.pyx``.

Everything else (metadata, dependencies) lives in pyproject.toml.  This file only
probes for OpenMP and cythonizes the single extension module.  Set
``PYSPH_FRAC_NO_OPENMP=1`` to force a serial build (delete ``build/`` first:
setuptools does not notice changed compiler flags).
"""

import os
import shutil
import subprocess
import sys
import tempfile
import textwrap

import numpy as np
from Cython.Build import cythonize
from setuptools import Extension, setup

PROBE = textwrap.dedent(
    """
    #include <omp.h>
    #include <stdio.h>
    int main(void) {
        int n = 0;
        #pragma omp parallel reduction(+:n)
        n += 1;
        printf("%d", n);
        return n > 0 ? 0 : 1;
    }
    """
)


def openmp_flags():
    """Return (compile_args, link_args) for OpenMP, or ([], []) if it is unusable."""
    if os.environ.get("PYSPH_FRAC_NO_OPENMP", "0") not in ("", "0"):
        print("pysph_frac: PYSPH_FRAC_NO_OPENMP set, building serially", file=sys.stderr)
        return [], []
    if sys.platform == "win32":
        return ["/openmp"], []
    if sys.platform == "darwin":
        candidates = [(["-Xpreprocessor", "-fopenmp"], ["-lomp"]), (["-fopenmp"], ["-fopenmp"])]
    else:
        candidates = [(["-fopenmp"], ["-fopenmp"])]
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc.split()[0]) is None:
        cc = "gcc"
    tmp = tempfile.mkdtemp()
    try:
        src = os.path.join(tmp, "probe.c")
        exe = os.path.join(tmp, "probe")
        with open(src, "w") as fh:
            fh.write(PROBE)
        for cflags, lflags in candidates:
            cmd = cc.split() + cflags + [src, "-o", exe] + lflags
            try:
                subprocess.run(cmd, check=True, capture_output=True, timeout=60)
                subprocess.run([exe], check=True, capture_output=True, timeout=60)
                return cflags, lflags
            except (OSError, subprocess.SubprocessError):
                continue
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(
        "\n*** pysph_frac WARNING: OpenMP not available with compiler "
        f"'{cc}'; building the compiled core SERIALLY (one thread). ***\n",
        file=sys.stderr,
    )
    return [], []


omp_c, omp_l = openmp_flags()
# -ffp-contract=off: no fused multiply-adds, so the compiled loops round as the NumPy
# references do on every machine.  -fno-math-errno: sqrt is the bare instruction; with
# errno kept, gcc adds a libm call path per sqrt that acts as a memory clobber, and the
# pair loops reload their operands after every one.
if sys.platform != "win32":
    extra_compile = ["-O3", "-ffp-contract=off", "-fno-math-errno"]
else:
    extra_compile = ["/O2"]

ext = Extension(
    "pysph_frac._core",
    sources=["ext/_core.pyx"],
    include_dirs=["ext", np.get_include()],
    define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
    extra_compile_args=extra_compile + omp_c,
    extra_link_args=omp_l,
)

setup(
    ext_modules=cythonize(
        [ext],
        compiler_directives={
            "language_level": 3,
            "boundscheck": False,
            "wraparound": False,
            "cdivision": True,
            "initializedcheck": False,
        },
    )
)
