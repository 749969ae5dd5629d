"""Code versions for cache keys: a digest of exactly the source a stage's result depends on.

A stage is a cache hit only when its inputs, parameters *and code* are unchanged. The code part is
computed, never kept by hand: it is the sha256 of every ``workbench`` source file the stage's module
reaches through imports — the static import closure, read with :mod:`ast` from the files without
importing them. Imports inside functions (the lazy ones) count; so do the lazy re-exports of a
package (its ``__init__.pyi`` stub, or module names written as strings), and the package data a
reached package ships (``defaults/*.toml``). Editing a helper re-runs exactly the stages that reach
it; editing the README re-runs nothing.

``from workbench.rig import SimulatedRig`` reaches ``rig/__init__.py`` and the one submodule that
defines ``SimulatedRig`` (as the stub says), not every module of the package.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import json
import os
import platform
import re
from collections.abc import Iterable, Mapping
from importlib.metadata import version as dist_version
from pathlib import Path

from workbench.pipelines import DIST_NAME

#: The installed subpackages of the ``workbench`` namespace.
SUBPACKAGES = ("rig", "ident", "design", "datasets", "paper", "pipelines")

_MODULE_STRING = re.compile(r"^workbench(\.[A-Za-z_][A-Za-z0-9_]*)+$")


def installed_roots() -> dict[str, Path]:
    """``{"rig": folder, ...}``: where each subpackage's files are, found without importing it."""
    roots = {}
    for name in SUBPACKAGES:
        spec = importlib.util.find_spec(f"workbench.{name}")
        if spec is None or not spec.submodule_search_locations:
            continue
        roots[name] = Path(next(iter(spec.submodule_search_locations)))
    return roots


class SourceTree:
    """The ``workbench`` source files under ``roots`` (``{"rig": Path, ...}``), read lazily."""

    def __init__(self, roots: Mapping[str, Path]):
        self.roots = {k: Path(v) for k, v in roots.items()}
        self._imports: dict[str, frozenset[tuple[str, str | None]]] = {}
        self._bytes: dict[Path, bytes] = {}
        self._files: dict[str, list[Path]] = {}
        self._names: dict[Path, str] = {}
        self._scans: dict[str, dict[str, list]] = {}
        self._data: dict[str, list[Path]] = {}
        self._indexed = False
        self._cache = _ScanCache.load()

    def _index(self) -> None:
        """One walk over the roots: the files of every module, their relative names and the
        package data (``defaults/*``) -- so that the closure never stats a file twice."""
        if self._indexed:
            return
        self._indexed = True
        for pkg, root in self.roots.items():
            top = str(root)
            for dirpath, dirnames, filenames in os.walk(top):
                dirnames[:] = [d for d in dirnames if d != "__pycache__"]
                rel = os.path.relpath(dirpath, top)
                parts = [] if rel == "." else rel.split(os.sep)
                here = Path(dirpath)
                if parts and parts[-1] == "defaults":
                    owner = ".".join(["workbench", pkg, *parts[:-1]])
                    for name in sorted(filenames):
                        path = here / name
                        self._data.setdefault(owner, []).append(path)
                        self._names[path] = "/".join([pkg, *parts, name])
                    continue
                package = ".".join(["workbench", pkg, *parts])
                if "__init__.py" in filenames:
                    self._files[package] = [here / n for n in ("__init__.py", "__init__.pyi") if n in filenames]
                for name in filenames:
                    stem, ext = os.path.splitext(name)
                    if ext == ".py" and stem != "__init__":
                        self._files.setdefault(f"{package}.{stem}", [here / name])
                    if ext in (".py", ".pyi"):
                        self._names[here / name] = "/".join([pkg, *parts, name])

    def read(self, path: Path) -> bytes:
        data = self._bytes.get(path)
        if data is None:
            data = self._bytes[path] = path.read_bytes()
        return data

    def _scan(self, path: Path) -> dict[str, list]:
        """What the file imports and re-exports, from its ``ast`` (cached by content hash: parsing
        is what costs, and the same bytes always give the same answer)."""
        data = self.read(path)
        key = hashlib.sha256(data).hexdigest()
        scan = self._scans.get(key) or self._cache.get(key)
        if scan is None:
            scan = _scan_source(data, str(path))
            self._cache.put(key, scan)
        self._scans[key] = scan
        return scan

    # -- where a module lives -------------------------------------------------------------------
    def files_of(self, module: str) -> list[Path]:
        """The source file(s) of ``module`` (``__init__.py`` and its ``.pyi`` stub for a package)."""
        self._index()
        return self._files.get(module, [])

    def is_package(self, module: str) -> bool:
        files = self.files_of(module)
        return bool(files) and files[0].name == "__init__.py"

    def relative_name(self, path: Path) -> str:
        """``rig/sim.py``: the same for an editable install, a wheel or a copy of the tree."""
        self._index()
        name = self._names.get(path)
        if name is None:
            for pkg, root in self.roots.items():
                if path.is_relative_to(root):
                    name = self._names[path] = f"{pkg}/{path.relative_to(root).as_posix()}"
                    break
            else:
                raise ValueError(f"{path} is not under the workbench sources")
        return name

    # -- what a module imports ------------------------------------------------------------------
    def imports(self, module: str) -> frozenset[tuple[str, str | None]]:
        """``(module, name)`` pairs ``module`` imports anywhere in its files (``name`` None: the
        module itself). Relative imports are resolved; string constants naming a ``workbench``
        module count as imports of it (``import_module`` tables)."""
        if module in self._imports:
            return self._imports[module]
        package = module if self.is_package(module) else module.rpartition(".")[0]
        found: set[tuple[str, str | None]] = set()
        for path in self.files_of(module):
            scan = self._scan(path)
            found.update((name, None) for name in scan["imports"])
            for mod, level, names in scan["from"]:
                base = _absolute(mod, level, package)
                found.update((base, name) for name in names)
            found.update((name, None) for name in scan["strings"])
        result = frozenset((m, n) for m, n in found if m.startswith("workbench."))
        self._imports[module] = result
        return result

    def provider(self, package: str, name: str) -> str | None:
        """The submodule of ``package`` that a lazy re-export of ``name`` loads, if the package's
        ``__init__`` (stub or ``_LAZY`` table) says so."""
        for path in self.files_of(package):
            scan = self._scan(path)
            for mod, level, names in scan["from"]:
                if name in names:
                    return _absolute(mod, level, package)
            for mod, names in scan["tables"]:
                if name in names:
                    return mod
        return None

    # -- the closure ----------------------------------------------------------------------------
    def closure(self, module: str) -> list[Path]:
        """Every source file ``module`` reaches through imports (itself and its packages included)."""
        seen: set[str] = set()
        todo = [module]
        while todo:
            mod = todo.pop()
            if mod in seen or not self.files_of(mod):
                continue
            seen.add(mod)
            parent = mod.rpartition(".")[0]
            if parent.count(".") >= 1:  # importing a.b.c runs a/b/__init__ first
                todo.append(parent)
            for target, name in self.imports(mod):
                if name is None or name == "*":
                    todo.append(target)
                    continue
                sub = f"{target}.{name}"
                if self.files_of(sub):
                    todo.append(sub)
                    todo.append(target)
                elif self.is_package(target):
                    todo.append(target)
                    provider = self.provider(target, name)
                    if provider and provider != target:
                        todo.append(provider)
                else:
                    todo.append(target)
        files: set[Path] = set()
        for mod in seen:
            files.update(self.files_of(mod))
            if self.is_package(mod):  # package data shipped beside the modules
                files.update(self._data.get(mod, ()))
        return sorted(files, key=self.relative_name)

    def digest(self, module: str) -> str:
        """sha256 over (relative path, bytes) of the closure of ``module``."""
        h = hashlib.sha256()
        for path in self.closure(module):
            h.update(self.relative_name(path).encode())
            h.update(b"\0")
            h.update(self.read(path))
            h.update(b"\0")
        self._cache.save()
        return h.hexdigest()


def _scan_source(data: bytes, filename: str) -> dict[str, list]:
    """``imports`` (``import a.b``), ``from`` (``[module, level, [names as bound]]``), ``strings``
    (constants naming a workbench module) and ``tables`` (``{"workbench.x": ("name", ...)}`` dict
    entries: the lazy re-export tables) of one source file."""
    out: dict[str, list] = {"imports": [], "from": [], "strings": [], "tables": []}
    for node in ast.walk(ast.parse(data, filename=filename)):
        if isinstance(node, ast.Import):
            out["imports"].extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            out["from"].append([node.module, node.level, [a.asname or a.name for a in node.names]])
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and _MODULE_STRING.match(node.value):
            out["strings"].append(node.value)
        elif isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and isinstance(key.value, str) and _MODULE_STRING.match(key.value):
                    out["tables"].append([key.value, sorted(set(_strings(value)))])
    return out


class _ScanCache:
    """Import scans by file sha256, kept in the user's cache folder between runs (best effort: an
    unwritable or damaged cache only costs the parsing again)."""

    VERSION = 1

    def __init__(self, path: Path | None, entries: dict[str, dict[str, list]]):
        self.path = path
        self.entries = entries
        self.used: set[str] = set()
        self.dirty = False

    @classmethod
    def load(cls) -> _ScanCache:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        path = Path(base) / "workbench" / f"import-scans-v{cls.VERSION}.json"
        try:
            entries = json.loads(path.read_text())
            if not isinstance(entries, dict):
                entries = {}
        except (OSError, ValueError):
            entries = {}
        return cls(path, entries)

    def get(self, key: str) -> dict[str, list] | None:
        scan = self.entries.get(key)
        if scan is not None:
            self.used.add(key)
        return scan

    def put(self, key: str, scan: dict[str, list]) -> None:
        self.entries[key] = scan
        self.used.add(key)
        self.dirty = True

    def save(self) -> None:
        if not self.dirty or self.path is None:
            return
        if len(self.entries) > 2 * len(self.used) + 500:  # scans of files long since edited
            self.entries = {k: v for k, v in self.entries.items() if k in self.used}
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps(self.entries))
            os.replace(tmp, self.path)
            self.dirty = False
        except OSError:
            self.path = None


def _absolute(module: str | None, level: int, package: str) -> str:
    if level == 0:
        return module or ""
    parts = package.split(".")
    base = ".".join(parts[: len(parts) - level + 1])
    return f"{base}.{module}" if module else base


def _strings(node: ast.AST) -> Iterable[str]:
    for sub in ast.walk(node):
        if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
            yield sub.value


@functools.cache
def _installed_tree() -> SourceTree:
    return SourceTree(installed_roots())


def code_version(module: str, *, tree: SourceTree | None = None) -> str:
    """``<dist version>+<12 hex>`` of the import closure of ``module`` (a stage module).

    For the installed sources the answer is computed once per process (acquire asks for every
    experiment of a campaign); a given ``tree`` is always read afresh."""
    if tree is None:
        return _installed_code_version(module)
    return f"{_dist_version()}+{tree.digest(module)[:12]}"


@functools.cache
def _dist_version() -> str:
    # read once per process: importlib.metadata parses the METADATA file on every call
    return dist_version(DIST_NAME)


@functools.cache
def _installed_code_version(module: str) -> str:
    return f"{_dist_version()}+{_installed_tree().digest(module)[:12]}"


def environment() -> dict[str, str]:
    """Versions of what computed a result, for manifests (not part of the cache key)."""
    out = {"python": platform.python_version(), "machine": platform.machine()}
    for name in ("numpy", "scipy", "control", "numba", "pandas", "pyarrow", "mcap"):
        try:
            out[name] = dist_version(name)
        except Exception:  # noqa: BLE001 - optional
            pass
    return out
