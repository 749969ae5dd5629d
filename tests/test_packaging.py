"""The install layout: every package folder is in the explicit list, no bare top-level names."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("rig", "ident", "design", "datasets", "paper", "pipelines")


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_package_folder_is_listed():
    tool = _pyproject()["tool"]["setuptools"]
    listed = set(tool["packages"])
    mapping = tool["package-dir"]
    found = set()
    for folder in FOLDERS:
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            name = ".".join(("workbench", folder, *rel.parts))
            found.add(name)
        assert mapping[f"workbench.{folder}"] == folder
    assert found <= listed, f"missing from pyproject packages: {sorted(found - listed)}"
    assert not (ROOT / "workbench").exists(), "a root folder named workbench/ would shadow the package"


def test_no_bare_top_level_modules_get_imported(tmp_path):
    code = (
        "import sys, workbench.pipelines.cli.app, workbench.rig, workbench.ident, workbench.design, "
        "workbench.datasets, workbench.paper\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {set(FOLDERS)!r})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "", f"bare top-level modules imported: {out.stdout}"


def test_installed_console_script_runs(tmp_path):
    # the script of this interpreter's environment (a `workbench` elsewhere on PATH may belong to
    # another environment), else the one on PATH
    beside = Path(sys.executable).parent / "workbench"
    exe = str(beside) if beside.is_file() else shutil.which("workbench")
    if exe is None:
        pytest.skip("the workbench console script is not on PATH (package not installed)")
    version = subprocess.run([exe, "--version"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert version.returncode == 0, version.stderr
    assert version.stdout.startswith("workbench ")
    help_ = subprocess.run([exe, "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert help_.returncode == 0
    for command in ("acquire", "identify", "design", "validate", "run", "ls"):
        assert command in help_.stdout, f"{command} missing from --help"


def _all_modules() -> list[str]:
    mods = []
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            if parts and parts[-1] == "__main__":
                continue
            mods.append(".".join(["workbench", folder, *parts]))
    return mods


def test_every_module_imports_on_its_own(tmp_path):
    """No import cycles hidden by import order: each module in a fresh interpreter (in batches of
    interpreters run concurrently, each importing exactly one module)."""
    mods = _all_modules()
    assert len(mods) > 60
    procs = {}
    failures = {}
    for i in range(0, len(mods), 8):
        batch = mods[i:i + 8]
        procs = {m: subprocess.Popen([sys.executable, "-c", f"import {m}"], cwd=tmp_path, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True) for m in batch}
        for m, p in procs.items():
            _out, err = p.communicate(timeout=300)
            if p.returncode != 0:
                failures[m] = err.strip().splitlines()[-1] if err.strip() else f"exit {p.returncode}"
    assert not failures, failures
