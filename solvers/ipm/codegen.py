"""Where generated kernels live: their source written once to a cache folder, imported from there.

The in-house solver compiles straight-line code for the structure of each
problem (:mod:`.gen_riccati`, :mod:`.gen_rows`, :mod:`.gen_gradient`). A
generated source is written to ``{prefix}_{hash}.py`` in the first writable of
``QPWASH_CODEGEN_DIR``, ``~/.cache/qpwash/riccati`` and the system's temporary
folder, and imported from there, so that numba's on-disk cache
(``cache=True`` in every generated function) keeps the compiled code between
processes: a new structure compiles once per machine.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from types import ModuleType

__all__ = ["compiled", "indent", "terms_sum"]

_LOADED: dict[str, ModuleType] = {}


def compiled(text: str, prefix: str) -> ModuleType:
    """The module of the generated source ``text`` (written to the cache folder, imported once a process)."""
    key = f"{prefix}_{hashlib.sha1(text.encode()).hexdigest()[:16]}"
    if key not in _LOADED:
        path = _write(f"{key}.py", text)
        name = f"_qpwash_{key}"
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:  # pragma: no cover - a .py file always has a loader
            raise ImportError(f"cannot load the generated kernels {path}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # numba's on-disk cache finds the module's globals by its name
        spec.loader.exec_module(module)
        _LOADED[key] = module
    return _LOADED[key]


def _write(name: str, text: str) -> Path:
    """Write ``text`` to ``name`` in the first writable cache folder (atomically; kept if equal)."""
    folders = [os.environ.get("QPWASH_CODEGEN_DIR", ""), str(Path.home() / ".cache" / "qpwash" / "riccati")]
    folders.append(os.path.join(tempfile.gettempdir(), f"qpwash-riccati-{os.getuid()}"))
    for folder in filter(None, folders):
        path = Path(folder) / name
        try:
            if path.is_file() and path.read_text() == text:
                return path
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)
            return path
        except OSError:
            continue
    raise OSError(f"no writable folder for the generated kernels (tried {folders})")


def terms_sum(terms: list[str]) -> str:
    """``a + b + ...`` of source terms (``0.0`` for none)."""
    return " + ".join(terms) if terms else "0.0"


def indent(lines: list[str], depth: int) -> list[str]:
    """``lines`` indented by ``depth`` levels of four spaces."""
    return [" " * (4 * depth) + line for line in lines]
