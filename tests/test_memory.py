"""pipeline.run.memory: freed large arrays are reused, not faulted in again (glibc)."""

import subprocess
import sys

import pytest

PROBE = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from pipeline.run.memory import keep_freed_memory
    keep_freed_memory()
def faults(n):
    a = np.ones(n)  # 400 MB, touched
    del a
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    b = np.ones(n)
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0
faults(50_000_000)
print(faults(50_000_000))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_a_freed_large_array_is_reused_without_page_faults():
    """400 MB allocated, freed, allocated again: without the setting glibc maps it afresh and faults every page in
    again (about 100 000 faults of 4 KB, or 200 of 2 MB where numpy's huge-page hint applies), each page zeroed
    by the kernel; with it (``keep_freed_memory()``, as the CLI's main calls it) the heap's pages are reused: (almost) no fault."""
    def run(mode, **env):
        base = {k: v for k, v in __import__("os").environ.items() if k != "MASTAIM_KEEP_FREED_MEMORY"}
        out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True,
                             env={**base, **env})
        return int(out.stdout.split()[-1])

    plain = run("plain")
    kept = run("keep")
    off = run("keep", MASTAIM_KEEP_FREED_MEMORY="0")
    assert plain >= 150 and off >= 150 and 0 <= kept < min(plain, off) / 10, (plain, kept, off)
