"""The package interface: lazy names that type checkers see as the real objects."""

import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import workbench.design as design

STUB = Path(design.__file__).with_suffix(".pyi")


def test_stub_ships_next_to_the_package_and_lists_every_public_name():
    assert STUB.is_file()
    tree = ast.parse(STUB.read_text())
    imported = {a.asname or a.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) for a in node.names}
    listed = next(ast.literal_eval(n.value) for n in tree.body
                  if isinstance(n, ast.Assign) and n.targets[0].id == "__all__")
    assert set(listed) == imported == set(design.__all__)
    for name in design.__all__:   # every name resolves at run time (lazy_loader reads the stub)
        assert getattr(design, name) is not None, name


def test_function_names_stay_functions_after_their_modules_load():
    import workbench.design._bounds  # noqa: F401  (a private module loaded directly)
    import workbench.design._check  # noqa: F401

    assert callable(design.check) and callable(design.bounds) and callable(design.templates)
    assert design.check.__module__ == "workbench.design._check"


def test_importing_the_paper_module_loads_no_heavy_dependency():
    code = ("import sys, workbench.design.paper, workbench.design; "
            "print(sorted(m for m in ('control', 'scipy.signal', 'numba') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def _source_tree(tmp_path: Path) -> Path:
    """A ``workbench`` folder of links to the packages' source folders, whatever the install
    mode (a plain editable install maps the packages through an import hook mypy cannot see)."""
    import workbench.datasets
    import workbench.ident
    import workbench.pipelines
    import workbench.rig

    root = tmp_path / "src" / "workbench"
    root.mkdir(parents=True)
    for pkg in (design, workbench.rig, workbench.ident, workbench.datasets, workbench.pipelines):
        (root / pkg.__name__.rsplit(".", 1)[1]).symlink_to(Path(pkg.__file__).parent, target_is_directory=True)
    return root.parent


def test_mypy_sees_the_real_classes_and_functions(tmp_path):
    snippet = tmp_path / "use_design.py"
    snippet.write_text(textwrap.dedent("""
        from workbench.design import CONTROLLER_STRUCTURES, Spec, check, loopshape
        reveal_type(Spec)
        reveal_type(check)
        reveal_type(loopshape)
        reveal_type(CONTROLLER_STRUCTURES)
        check(1, 2, 3, 4)
    """))
    res = subprocess.run([sys.executable, "-m", "mypy", "--no-error-summary", "--follow-imports=silent",
                          "--ignore-missing-imports", "--cache-dir", str(tmp_path / "cache"), str(snippet)],
                         capture_output=True, text=True, env={**os.environ, "MYPYPATH": str(_source_tree(tmp_path))})
    out = res.stdout
    revealed = [line for line in out.splitlines() if "Revealed type" in line]
    assert len(revealed) == 4, out
    assert "workbench.design.spec.Spec" in revealed[0] and "Any" not in revealed[0], out
    assert "-> workbench.design._check.CheckReport" in revealed[1], out
    assert "-> workbench.design._loopshape.LoopshapeResult" in revealed[2], out
    assert "workbench.design.loopshape_structure.ControllerStructure" in revealed[3], out
    # a wrong call is an error: the name is not Any
    assert 'Argument 1 to "check" has incompatible type "int"' in out, out
