"""Code versions are computed from the import closure of each stage, never kept by hand.

Each test edits a copy of the source tree and checks that exactly the stages whose closure reaches
the edited file get a new code version (and so stop being cache hits).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from workbench.datasets import Store
from workbench.pipelines.stages.provenance import SUBPACKAGES, SourceTree, code_version, installed_roots

REPO = Path(__file__).resolve().parents[3]
STAGES = ("acquire", "identify", "design", "validate", "energy", "report")


def _stage_module(stage: str) -> str:
    return f"workbench.pipelines.stages.{stage}"


@pytest.fixture
def tree_copy(tmp_path: Path) -> Path:
    for name in SUBPACKAGES:
        shutil.copytree(REPO / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


def _versions(root: Path) -> dict[str, str]:
    tree = SourceTree({name: root / name for name in SUBPACKAGES})
    return {stage: tree.digest(_stage_module(stage)) for stage in STAGES}


def _reaching(root: Path, relative: str) -> set[str]:
    tree = SourceTree({name: root / name for name in SUBPACKAGES})
    return {stage for stage in STAGES
            if relative in {tree.relative_name(p) for p in tree.closure(_stage_module(stage))}}


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, f"{old!r} not in {path}"
    path.write_text(text.replace(old, new, 1))


def test_the_copy_gives_the_installed_versions(tree_copy):
    installed = SourceTree(installed_roots())
    assert _versions(tree_copy) == {s: installed.digest(_stage_module(s)) for s in STAGES}


def test_a_helper_of_the_recording_io_changes_exactly_the_stages_that_use_it(tree_copy):
    before = _versions(tree_copy)
    reaching = _reaching(tree_copy, "pipelines/io/rigio.py")
    # acquire and validate write recordings through it (imported inside their compute functions)
    assert {"acquire", "validate"} <= reaching
    assert not {"identify", "design", "report"} & reaching
    (tree_copy / "pipelines/io/rigio.py").write_text(
        (tree_copy / "pipelines/io/rigio.py").read_text() + "\n\ndef _helper():\n    return 1\n")
    after = _versions(tree_copy)
    assert {s for s in STAGES if before[s] != after[s]} == reaching


def test_a_constant_of_the_paper_module_changes_exactly_the_stages_that_reach_it(tree_copy):
    before = _versions(tree_copy)
    reaching = _reaching(tree_copy, "design/paper.py")
    assert {"identify", "design", "validate"} <= reaching
    _edit(tree_copy / "design/paper.py", "from __future__ import annotations",
          "from __future__ import annotations\n\n_EDITED_IN_A_TEST = 1.0")
    after = _versions(tree_copy)
    assert {s for s in STAGES if before[s] != after[s]} == reaching
    assert set(STAGES) - reaching, "some stage must not reach the paper module (else the test shows nothing)"


def test_a_module_imported_only_inside_a_function_counts(tree_copy):
    # rig/loop.py is imported only inside acquire's and validate's compute functions
    reaching = _reaching(tree_copy, "rig/loop.py")
    assert {"acquire", "validate"} <= reaching
    assert "identify" not in reaching and "design" not in reaching
    before = _versions(tree_copy)
    (tree_copy / "rig/loop.py").write_text((tree_copy / "rig/loop.py").read_text() + "\n# edited\n")
    after = _versions(tree_copy)
    assert {s for s in STAGES if before[s] != after[s]} == reaching


def test_package_data_counts_and_files_outside_the_packages_do_not(tree_copy):
    before = _versions(tree_copy)
    defaults = sorted((tree_copy / "rig/defaults").glob("*.toml"))
    assert defaults, "the rig ships its default parameters"
    defaults[0].write_text(defaults[0].read_text() + "\n# edited\n")
    after = _versions(tree_copy)
    changed = {s for s in STAGES if before[s] != after[s]}
    assert "acquire" in changed and "report" not in changed
    # a file next to the packages (the README, a test) is no part of any closure
    (tree_copy / "README.md").write_text("edited")
    assert _versions(tree_copy) == after


def test_a_new_code_version_is_a_cache_miss(tmp_path):
    store = Store(tmp_path / "store")
    cv = code_version(_stage_module("design"))
    with store.draft("design", {"x": 1}, [], cv) as d:
        d.write_json("a", {"b": 1})
    assert store.find_cached("design", {"x": 1}, [], cv) == d.id
    assert store.find_cached("design", {"x": 1}, [], cv + "-edited") is None


def test_a_constant_of_the_paper_constants_package_changes_exactly_the_stages_that_reach_it(tree_copy):
    # workbench.paper is a root package of its own: its files are part of the closures that reach it
    before = _versions(tree_copy)
    reaching = _reaching(tree_copy, "paper/__init__.py")
    assert {"acquire", "identify", "design", "validate"} <= reaching
    _edit(tree_copy / "paper/__init__.py", "PAPER_LADDER_STEP_S: float = 5.0", "PAPER_LADDER_STEP_S: float = 4.0")
    after = _versions(tree_copy)
    assert {s for s in STAGES if before[s] != after[s]} == reaching
