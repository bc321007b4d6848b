"""The documentation site's generated pages: a page per CLI command, the backend table complete."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


@pytest.fixture(scope="module")
def ext():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        import qpwash_sphinx

        yield qpwash_sphinx
    finally:
        sys.path.remove(str(DOCS / "_ext"))


def test_every_command_has_a_generated_reference_on_its_page(ext) -> None:
    paths = ext.command_paths()
    assert ("solve",) in paths and ("ride", "jsbsim") in paths
    index = (DOCS / "cli" / "index.md").read_text(encoding="utf-8")
    for words in paths:
        page = DOCS / "cli" / f"{words[0]}.md"
        assert page.exists(), f"no page for qpwash {' '.join(words)}"
        text = page.read_text(encoding="utf-8")
        assert "```{qpwash-cli} " + " ".join(words) + "\n" in text, (
            f"{page.name} lacks qpwash {' '.join(words)}"
        )
        assert f"\n{words[0]}\n" in index, f"cli/index.md does not list {words[0]}"


def test_find_parser_reaches_every_option_of_a_subcommand(ext) -> None:
    options = {o for a in ext.find_parser(("ride", "jsbsim"))._actions for o in a.option_strings}
    assert {"--dt", "--duration", "--start", "--root", "-o", "--output"} <= options
    with pytest.raises(KeyError):
        ext.find_parser(("no-such-command",))


def test_the_backend_table_lists_the_registry(ext) -> None:
    from qpwash.solvers import all_backends

    header, rows = ext.backend_rows()
    assert header[:3] == ["backend", "family", "installed"]
    assert sorted(row[0] for row in rows) == sorted(all_backends())
