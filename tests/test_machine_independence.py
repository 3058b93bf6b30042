"""mjarl's shipped numerics give the same bytes whatever kernels the CPU selects.

tests/numerics_probe.py runs a short `paper` attack (against `rl`), a short `a2c` attack (against `rl`), a
short `strong` attack (against the zoo's ACC) and a drive of each follower of the goldens (rl, il,
il_naturalistic and zoo followers) in a fresh process, once as this machine chooses its kernels and once with
other choices forced, the way another CPU would make them: OpenBLAS's Prescott kernels, numpy without its
AVX2 (x86-64-v3) loops, ATen's default (non-vectorised) capability, MKL's compatible code path, glibc's
libm without its FMA variants, numba compiling for a generic x86-64 CPU (SSE2, no FMA: mjarl.nn.kernels).
The results must be equal, byte for byte; the canaries (numpy's matmul and exp, a torch MLP, torch's
normal sampler, a numba sum compiled with fastmath) must differ, which shows that the forced setting did reach
other kernels, so that the equality is not vacuous."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = Path(__file__).parent / "numerics_probe.py"
OTHER_KERNELS = {
    "OPENBLAS_CORETYPE": "Prescott",
    "NPY_DISABLE_CPU_FEATURES": "X86_V3",
    "ATEN_CPU_CAPABILITY": "default",
    "MKL_CBWR": "COMPATIBLE",
    "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX2_Usable,-FMA_Usable",
    "NUMBA_CPU_NAME": "generic",
}
KERNEL_VARIABLES = (*OTHER_KERNELS, "OPENBLAS_L2_SIZE", "MKL_ENABLE_INSTRUCTIONS", "NUMBA_CPU_FEATURES")


def _probe(extra: dict) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in KERNEL_VARIABLES}
    # the probe imports the mjarl these tests run on (a script's path puts tests/, not the checkout, first)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(PROBE.parents[1]), env.get("PYTHONPATH")]))
    done = subprocess.run([sys.executable, str(PROBE)], env={**env, **extra}, capture_output=True, text=True,
                          timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_shipped_numerics_do_not_depend_on_the_cpus_kernels():
    native, other = _probe({}), _probe(OTHER_KERNELS)
    differing = sorted(k for k in native["canaries"] if native["canaries"][k] != other["canaries"][k])
    assert differing == sorted(native["canaries"]), f"the forced kernels must reach every canary; moved: {differing}"
    assert native["results"] == other["results"]
