"""The CPU a run is measured on, and forcing PIQP's build (``QPWASH_PIQP_BUILD``)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from qpwash.solvers import cpu

LOADED = (
    "import qpwash.solvers as s; s.all_backends(); import piqp; "
    "from qpwash.solvers.cpu import piqp_build; print(piqp_build())"
)


def _run(code: str, build: str | None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != cpu.PIQP_BUILD_ENV}
    if build is not None:
        env[cpu.PIQP_BUILD_ENV] = build
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)


def test_the_instruction_set_is_named_as_piqp_chooses_by_it() -> None:
    isa = cpu.instruction_set()
    widest = isa.split("+")[0]
    assert widest in ("avx512f", "avx2", "sse")
    assert (widest == "avx512f") == ("avx512f" in cpu.cpu_flags())
    assert isa.endswith("+fma") == ("fma" in cpu.cpu_flags())


def test_without_the_variable_piqp_loads_the_widest_build_the_cpu_runs() -> None:
    expected = {"avx512f": "avx512", "avx2": "avx2", "sse": "generic"}[cpu.instruction_set().split("+")[0]]
    out = _run(LOADED, None)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == expected


@pytest.mark.parametrize("build", ["generic", "avx2"])
def test_the_variable_forces_a_build(build: str) -> None:
    if build == "avx2" and "avx2" not in cpu.cpu_flags():
        pytest.skip("this CPU has no AVX2")
    out = _run(LOADED, build)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == build


@pytest.mark.parametrize(
    ("value", "match"),
    [("avx9", "expected one of avx512, avx2, generic"), ("avx512", "no avx512f")],
)
def test_a_build_that_cannot_be_loaded_is_one_line_and_exit_2(value: str, match: str) -> None:
    if value == "avx512" and "avx512f" in cpu.cpu_flags():
        pytest.skip("this CPU runs the AVX-512 build")
    out = _run("from qpwash.cli import main; raise SystemExit(main(['solvers']))", value)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and "QPWASH_PIQP_BUILD" in lines[0]


def test_forcing_after_piqp_is_loaded_is_refused() -> None:
    code = (
        "import qpwash.solvers as s; s.all_backends(); import piqp; from qpwash.solvers import cpu\n"
        "other = 'generic' if cpu.piqp_build() != 'generic' else 'avx2'\n"
        "try:\n    cpu.force_piqp_build(other)\nexcept Exception as exc:\n    print(type(exc).__name__, exc)"
    )
    out = _run(code, None)
    assert "InputError" in out.stdout and "already loaded" in out.stdout, out.stdout + out.stderr
