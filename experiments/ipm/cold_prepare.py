"""What a new window structure costs to compile, from an empty cache, in each of two trees (issue 22).

    python experiments/ipm/cold_prepare.py [TREE ...]

For each tree (default: this checkout), twice and alternating, a fresh process with an empty
``QPWASH_CODEGEN_DIR`` (the generated kernels compile afresh; the package's own compiled helpers
stay in its ``__pycache__``) prepares one seeded 2-DOF window structure
(``tests/test_fftcg_windows.py``'s ``_random_window``: telban-cardullo, head 1 m, terminal,
seed 3) with ``loop.prepare(stages, window=True)``, and prints the seconds it took and the five
slowest compilations (numba dispatchers, the outermost first).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments" / "fftcg"))
from fftcg_ab import BOOT  # noqa: E402

PROBE = r"""
import sys, time
from numba.core import dispatcher
root = sys.argv[1]
sys.path.insert(0, root)
original = dispatcher.Dispatcher.compile
log, depth = [], [0]
def timed(self, sig):
    depth[0] += 1
    t = time.perf_counter()
    try:
        return original(self, sig)
    finally:
        depth[0] -= 1
        log.append((time.perf_counter() - t, depth[0], self.py_func.__name__))
dispatcher.Dispatcher.compile = timed
from tests.test_fftcg_windows import _random_window, operator_form
from qpwash.solvers.ipm.loop import prepare
from qpwash.solvers.ipm.structure import Stages
stages = Stages.of_pair(operator_form(_random_window("telban-cardullo", 1.0, True, 3)))
t = time.perf_counter()
prepare(stages, window=True)
slow = ", ".join(f"{name} {s:.1f} s (depth {d})" for s, d, name in sorted(log, reverse=True)[:5])
print(f"prepare {time.perf_counter() - t:.1f} s; slowest: {slow}")
"""


def main(trees: list[Path]) -> None:
    """Time each tree's cold preparation twice, alternating (see the module docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / "probe.py"
        probe.write_text(PROBE)
        for _ in range(2):
            for tree in trees:
                env = {
                    **os.environ,
                    "QPWASH_CODEGEN_DIR": tempfile.mkdtemp(dir=tmp),
                    "OPENBLAS_NUM_THREADS": "1",
                }
                env.pop("PYTHONPATH", None)
                cmd = [sys.executable, "-c", BOOT, str(tree), str(probe), str(ROOT)]
                out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
                print(tree, out.stdout.strip())


if __name__ == "__main__":
    main([Path(a).resolve() for a in sys.argv[1:]] or [ROOT])
