"""The speed targets of issue 21, side by side: the revision before ``solvers/ipm`` and this checkout.

    python experiments/ipm/speed.py BASE_REV OUT_DIR [MEASURE ...]

Exports ``BASE_REV`` like ``experiments/ipm/ab.py`` and runs each measurement in a
fresh process per tree (``qpwash`` and ``qpwash.solvers`` from that tree), the
trees alternating, ``REPEATS`` times each; writes ``OUT_DIR/speed.json`` (every
run) and ``OUT_DIR/speed.md`` (medians and ratios). Measurements (default: all):

* ``factor``: the coupled Riccati factor per sample at N = 1e5
  (``experiments/ipm/factor_probe.py``; target: new >= 5x faster);
* ``hexapod-1e5``: one hexapod QP at N = 1e5, mid (the scenario of the committed
  ``results/hexapod/fftcg``: ``experiments/scenarios/hexapod-random6-qp.toml``), ``fftcg``
  and ``fftcg_stored`` (before ``solvers/ipm`` both stored the coupled gains); target:
  >= 4x faster;
* ``hexapod-1e4``: the same at N = 1e4 and the box six-DOF QP of the same ride (its
  hexapod and cylinder left out), both variants; target: hexapod / box <= 2.5 (new);
* ``2dof-1e5``: ``experiments/fftcg/fftcg_large.py``'s random ride at N = 1e5 with ``fftcg``
  and ``fftcg_stored`` (target: not slower than 5 %).

Times are medians of the runs (``REPEATS``, 3); the CPU time of the solve is given beside the
wall clock (on the shared 2-core machine the wall clock includes waiting for a core).
"""

from __future__ import annotations

import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
REPEATS = int(os.environ.get("QPWASH_SPEED_REPEATS", "3"))
"""Runs per tree and measure (``QPWASH_SPEED_REPEATS`` overrides the 3)."""
LARGE = ROOT / "experiments" / "fftcg" / "fftcg_large.py"
HEXAPOD = ROOT / "experiments" / "scenarios" / "hexapod-random6-qp.toml"
ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MALLOC_MMAP_THRESHOLD_": "131072"}


def _load(name: str, path: Path) -> Any:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run(tree: Path, script: Path, *args: str) -> dict[str, Any]:
    """``script args OUT`` with ``tree``'s code in a fresh process; the JSON it writes."""
    boot = _load("fftcg_ab", ROOT / "experiments" / "fftcg" / "fftcg_ab.py").BOOT
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        env = {**os.environ, **ENV}
        env.pop("PYTHONPATH", None)
        cmd = [sys.executable, "-c", boot, str(tree), str(script), *args, str(out)]
        subprocess.run(cmd, check=True, env=env, cwd=tmp, stdout=subprocess.DEVNULL)
        result: dict[str, Any] = json.loads(out.read_text())
    return result


MEASURES: dict[str, list[tuple[str, Path, tuple[str, ...]]]] = {
    "factor": [("factor", HERE / "factor_probe.py", ("100000",))],
    "hexapod-1e5": [
        ("hexapod N=1e5 fftcg_stored", HERE / "speed_probe.py", (str(HEXAPOD), "100000", "fftcg_stored")),
        ("hexapod N=1e5 fftcg", HERE / "speed_probe.py", (str(HEXAPOD), "100000", "fftcg")),
    ],
    "hexapod-1e4": [
        ("hexapod N=1e4 fftcg", HERE / "speed_probe.py", (str(HEXAPOD), "10000", "fftcg")),
        ("box N=1e4 fftcg", HERE / "speed_probe.py", (str(HEXAPOD), "10000", "fftcg", "--box")),
        ("hexapod N=1e4 fftcg_stored", HERE / "speed_probe.py", (str(HEXAPOD), "10000", "fftcg_stored")),
        ("box N=1e4 fftcg_stored", HERE / "speed_probe.py", (str(HEXAPOD), "10000", "fftcg_stored", "--box")),
    ],
    "2dof-1e5": [
        ("2-DOF fftcg N=1e5", LARGE, ("100000",)),
        ("2-DOF fftcg_stored N=1e5", LARGE, ("100000", "fftcg_stored")),
    ],
}


def _large(tree: Path, args: tuple[str, ...]) -> dict[str, Any]:
    """``fftcg_large.py N OUT [SOLVER]`` (its output path is its second argument)."""
    boot = _load("fftcg_ab", ROOT / "experiments" / "fftcg" / "fftcg_ab.py").BOOT
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.json"
        env = {**os.environ, **ENV}
        env.pop("PYTHONPATH", None)
        script = LARGE
        cmd = [sys.executable, "-c", boot, str(tree), str(script), args[0], str(out), *args[1:]]
        subprocess.run(cmd, check=True, env=env, cwd=tmp, stdout=subprocess.DEVNULL)
        result: dict[str, Any] = json.loads(out.read_text())
    return result


def main(base: str, out: Path, measures: tuple[str, ...]) -> int:
    ab = _load("ab", HERE / "ab.py")
    trees = {"old": ab.export(base, ab.TREES / base), "new": ROOT}
    path = out / "speed.json"
    runs: dict[str, Any] = json.loads(path.read_text()) if path.is_file() else {}
    for measure in measures:
        for label, script, args in MEASURES[measure]:
            runs[label] = {"old": [], "new": []}
            for rep in range(REPEATS):
                for side, tree in trees.items():
                    result = (
                        _large(tree, args) if script.name == "fftcg_large.py" else run(tree, script, *args)
                    )
                    runs[label][side].append(result)
                    print(label, side, rep, json.dumps(result)[:300], flush=True)
                    out.mkdir(parents=True, exist_ok=True)
                    path.write_text(json.dumps(runs, indent=1, default=str) + "\n")  # every run kept
    report(base, out, runs)
    return 0


def _cpu() -> str:
    """The CPU's model name (``/proc/cpuinfo``) and its vector extensions of interest."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "unknown CPU"
    fields = dict(line.split(":", 1) for line in info.splitlines() if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    name, flags = fields.get("model name", ""), fields.get("flags", "").split()
    have = [f for f in ("avx2", "fma", "avx512f") if f in flags]
    return f"{name} ({', '.join(have) or 'no AVX2'}; {os.cpu_count()} cores)"


def report(base: str, out: Path, runs: dict[str, Any]) -> None:
    """``OUT_DIR/speed.md`` from the runs: medians per side, old / new, and the hexapod / box ratios."""
    figures = (
        "factor_wall_us_per_sample_median",
        "factor_cpu_us_per_sample_min",
        "solve_time_s",
        "cpu_s",
        "wall_time_s",
        "pipeline_cpu_s",
    )
    median: dict[tuple[str, str, str], float] = {}
    lines = [f"# Speed of issue 21: {base} (old) against this checkout (new), medians of the runs", ""]
    lines += [
        f"`python experiments/ipm/speed.py {base} {out} [MEASURE ...]`; {_cpu()}; one BLAS thread, each",
        "run in a fresh process, the trees alternating (old, new, old, ...). `solve_time_s` is the backend's",
        "wall clock,",
        "`cpu_s` the process's CPU time over the same call (on the shared machine the wall clock includes",
        "waiting for a core: compare the load column).",
        "",
        "| measure | figure | old | new | old / new | runs old, new | statuses | load (1 min) |",
        "|---|---|---:|---:|---:|---|---|---|",
    ]
    for label, sides in runs.items():
        if not sides["old"] or not sides["new"]:
            continue
        loads = [r["load_avg_1m"] for side in sides.values() for r in side if "load_avg_1m" in r]
        load = f"{min(loads):.1f}-{max(loads):.1f}" if loads else "-"
        found = {side: sorted({str(r.get("status", "")) for r in rows}) for side, rows in sides.items()}
        status = " / ".join(",".join(v) for v in found.values()) if found["old"] != [""] else "-"
        for key in figures:
            olds = [float(r[key]) for r in sides["old"] if key in r]  # the runs that record it
            news = [float(r[key]) for r in sides["new"] if key in r]
            if not olds or not news:
                continue
            a, b = statistics.median(olds), statistics.median(news)
            median[(label, key, "old")], median[(label, key, "new")] = a, b
            shown = f"{a:.4g} | {b:.4g} | {a / b:.3g} | {len(olds)}, {len(news)} | {status}"
            lines.append(f"| {label} | {key} | {shown} | {load} |")
    lines += ["", "Statuses: old / new, of every timed solve of that measure.", ""]
    ratios = []
    for variant in ("fftcg", "fftcg_stored"):
        for key in ("solve_time_s", "cpu_s"):
            found_ratio = []
            for side in ("old", "new"):
                hexa = median.get((f"hexapod N=1e4 {variant}", key, side))
                box = median.get((f"box N=1e4 {variant}", key, side))
                found_ratio.append(f"{hexa / box:.3g}" if hexa and box else "-")
            if found_ratio != ["-", "-"]:
                ratios.append(f"| {variant} | {key} | {found_ratio[0]} | {found_ratio[1]} |")
    if ratios:
        lines += ["Hexapod QP over the box six-DOF QP of the same ride at N = 1e4 (target: new <= 2.5):", ""]
        lines += ["| variant | figure | old | new |", "|---|---|---:|---:|", *ratios]
    (out / "speed.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    a = sys.argv[1:]
    if a[2:] == ["report"]:  # only rewrite speed.md from speed.json
        report(a[0], Path(a[1]), json.loads((Path(a[1]) / "speed.json").read_text()))
        sys.exit(0)
    sys.exit(main(a[0], Path(a[1]), tuple(a[2:]) or tuple(MEASURES)))
