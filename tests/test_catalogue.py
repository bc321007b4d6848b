"""experiments/catalogue.py: the generated READMEs are current, and a wrong manifest is caught."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def catalogue():
    spec = importlib.util.spec_from_file_location("catalogue", ROOT / "experiments" / "catalogue.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["catalogue"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_the_committed_pages_are_what_the_manifests_generate(catalogue) -> None:
    studies = catalogue.load_studies()
    stale = [
        str(path.relative_to(ROOT))
        for path, text in catalogue.pages(studies).items()
        if not path.exists() or path.read_text(encoding="utf-8") != text
    ]
    assert stale == [], "run python experiments/catalogue.py"


def test_every_result_folder_has_an_entry_and_every_named_path_exists(catalogue) -> None:
    assert catalogue.problems(catalogue.load_studies()) == []


def _tree(tmp_path: Path, study: str) -> Path:
    (tmp_path / "results" / "main").mkdir(parents=True)
    (tmp_path / "results" / "main" / "results.csv").write_text("git_revision,cpu\nabc123456789,EPYC\n")
    (tmp_path / "results" / "main" / "grid.json").write_text(json.dumps({"name": "main"}))
    (tmp_path / "results" / "stray").mkdir()
    (tmp_path / "results" / "stray" / "x.json").write_text("{}")
    (tmp_path / "experiments" / "main").mkdir(parents=True)
    (tmp_path / "experiments" / "main.toml").write_text('name = "main"\n')
    (tmp_path / "experiments" / "main" / "study.toml").write_text(study)
    return tmp_path


def test_a_stray_folder_a_missing_script_and_a_misnamed_grid_are_reported(catalogue, tmp_path) -> None:
    root = _tree(
        tmp_path,
        'title = "t"\norder = 1\nabout = "a"\n[[results]]\nfolder = "results/main"\n'
        'commands = ["qpwash run experiments/other.toml --out results/main", '
        '"python experiments/main/gone.py results/main"]\n',
    )
    found = catalogue.problems(catalogue.load_studies(root / "experiments"), root)
    assert found == [
        "results/stray: no study.toml names this folder (or one above it)",
        "experiments/main/study.toml: results/main: experiments/other.toml does not exist",
        "experiments/main/study.toml: results/main: experiments/main/gone.py does not exist",
        "experiments/main/study.toml: results/main: no command `qpwash run experiments/main.toml --out results/main`",
    ]


def test_revision_and_machine_come_from_the_rows_or_say_not_recorded(catalogue, tmp_path) -> None:
    root = _tree(tmp_path, 'title = "t"\norder = 1\nabout = "a"\n')
    main = catalogue.Result("results/main", "w", ())
    stray = catalogue.Result("results/stray", "w", ())
    assert catalogue.describe(main, set(), root)["revision"] == "`abc1234`"
    assert catalogue.describe(main, set(), root)["machine"] == "EPYC"
    assert catalogue.describe(main, set(), root)["isa"] == "not recorded"
    assert catalogue.describe(stray, set(), root)["revision"] == "not recorded"
