"""Test-wide settings: a deterministic hypothesis profile, the Agg backend, single-threaded BLAS.

Single-threaded BLAS, as the CLI uses (see ``workbench.pipelines.cli.app``): the matrices are small and
the machine has 2 cores, so threads only slow the fits down. Set before numpy is imported.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import settings  # noqa: E402

settings.register_profile("workbench", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("workbench")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.linalg  # noqa: E402
from scipy.signal import max_len_seq  # noqa: E402

# --- numba's on-disk cache, checked against the sources -------------------------------------------

#: The packages with cached numba kernels. numba keys each cached function on its own source file
#: only, so a kernel keeps code it inlined from another module of its package (``rig/model.py`` from
#: ``rig/hydraulics.py``) after that module changed: the tests would run the old code.
NUMBA_PACKAGES = ("workbench.rig", "workbench.design")


def sources_stamp(package_dir: Path) -> str:
    """SHA-256 over the names and contents of the package's ``.py`` files (sorted)."""
    import hashlib

    h = hashlib.sha256()
    for f in sorted(package_dir.glob("*.py")):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def drop_stale_numba_cache(package_dir: Path) -> bool:
    """Delete the package's cached kernels (``__pycache__/*.nbi``, ``*.nbc``) unless they were
    made from the package's current sources; record the sources' stamp. True when it deleted."""
    cache = package_dir / "__pycache__"
    stamp = cache / "workbench-numba-sources.sha256"
    now = sources_stamp(package_dir)
    if stamp.is_file() and stamp.read_text().strip() == now:
        return False
    stale = [*cache.glob("*.nbi"), *cache.glob("*.nbc")] if cache.is_dir() else []
    for f in stale:
        f.unlink(missing_ok=True)
    cache.mkdir(exist_ok=True)
    stamp.write_text(now + "\n")
    return bool(stale)


def pytest_configure(config) -> None:
    # once, in the controlling process, before any xdist worker starts (none loads a kernel yet);
    # with NUMBA_CACHE_DIR set the cache lives elsewhere and is the caller's to manage
    if hasattr(config, "workerinput") or os.environ.get("NUMBA_CACHE_DIR"):
        return
    import importlib.util

    for name in NUMBA_PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin is not None:
            drop_stale_numba_cache(Path(spec.origin).parent)


# --- shared fixtures: an independently written P2 reference simulator, PRBS inputs, real records ---


def _prbs(n_bits: int, bit: int, n_periods: int, amp: float = 0.5, off: float = 0.45) -> np.ndarray:
    seq = max_len_seq(n_bits)[0] * 2.0 - 1.0
    return off + amp * np.repeat(np.tile(seq, n_periods), bit)


def _ref_sim(k, t1, t2, u, ts, x0=None, offset=0.0):
    """P2 output by the matrix exponential of the (independently written) controllable form,
    stepped sample by sample; used only where the simulator under test is not."""
    den = np.array([t1 * t2, t1 + t2, 1.0])
    a1, a2 = den[1] / den[0], den[2] / den[0]
    A = np.array([[-a1, 1.0], [-a2, 0.0]])
    b = np.array([0.0, k / den[0]])
    M = np.zeros((3, 3))
    M[:2, :2] = A * ts
    M[:2, 2] = b * ts
    E = scipy.linalg.expm(M)
    phi, g = E[:2, :2], E[:2, 2]
    x = np.zeros(2) if x0 is None else np.array(x0, dtype=float)
    y = np.empty(u.size)
    for i in range(u.size):
        y[i] = x[0]
        x = phi @ x + g * u[i]
    return y + offset


@pytest.fixture(scope="session")
def prbs():
    return _prbs


@pytest.fixture(scope="session")
def ref_sim():
    return _ref_sim


@pytest.fixture(scope="session")
def steady_x0():
    def f(k, t1, t2, u0):
        x1 = k * u0
        return np.array([x1, (1 / t1 + 1 / t2) * x1])
    return f


@pytest.fixture(scope="session")
def realdata_dir() -> Path:
    """The public input/output records shipped with the tests (``tests/data/realdata``, see its README)."""
    return Path(__file__).resolve().parent / "data" / "realdata"


def _replay_state_space(d: dict, r: np.ndarray, y: np.ndarray, u0: float) -> tuple[np.ndarray, np.ndarray]:
    """The equations of ``workbench.rig.closed_loop`` in plain numpy: (u, v) for inputs r, y."""
    lo, hi = d["duty_min"], d["duty_max"]
    u0c = min(max(u0, lo), hi)
    xf = d["f_x0"] * r[0]
    x = d["x0"][:, 0] * r[0] + d["x0"][:, 1] * y[0] + d["x0"][:, 2] * u0c
    us, vs = [], []
    for rk, yk in zip(r, y, strict=True):
        rf = d["f_d"] * rk + (d["f_c"][0] - d["f_c"][1]) @ xf
        xf = d["f_a"] @ xf + d["f_b"] * rk + d["f_e"] * rf
        w = np.array([rf, yk, rf - yk])
        v = d["d"] @ w + (d["c"][0] - d["c"][1] + d["c"][2]) @ x
        u = min(max(v, lo), hi)
        xn = d["a"] @ x + d["b"] @ w + d["b_v"] * v + d["b_u"] * u + d["b_aw"] * (u - v)
        if u != v and (v > hi and w[2] > 0 or v < lo and w[2] < 0):
            xn = np.where(d["hold"], x, xn)
        x = np.clip(xn, d["x_min"], d["x_max"])
        us.append(u)
        vs.append(v)
    return np.array(us), np.array(vs)


@pytest.fixture(scope="session")
def replay_state_space():
    """The compiled loop's controller equations in plain numpy, to check ``to_state_space()`` exports."""
    return _replay_state_space


# --- the short campaign, computed once per test session (across pytest-xdist workers) ---

def _run_short_campaign(root: Path) -> dict:
    import json

    from typer.testing import CliRunner

    from workbench.pipelines.cli.app import app

    res = CliRunner(env={"COLUMNS": "250"}).invoke(app, ["--store", str(root), "-q", "run", "short", "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


@pytest.fixture(scope="session")
def short_campaign(tmp_path_factory) -> tuple[Path, dict]:
    """(store root, the ``workbench run short --json`` summary) of a store holding the short
    campaign, computed from empty once per session: under pytest-xdist the first worker that
    asks builds it in the directory all workers share (``getbasetemp().parent``) under a file
    lock, the others wait for it and read its summary (the pytest-xdist recipe). Read only:
    a test that writes into the store works on a copy (:func:`copy_store`)."""
    import json
    import os

    if os.environ.get("PYTEST_XDIST_WORKER") is None:  # one process: its own temporary directory
        root = tmp_path_factory.mktemp("short_campaign") / "store"
        return root, _run_short_campaign(root)
    from filelock import FileLock

    shared = tmp_path_factory.getbasetemp().parent
    root, done = shared / "short_campaign" / "store", shared / "short_campaign.json"
    with FileLock(str(done) + ".lock"):
        if not done.is_file():
            if root.exists():  # a build that did not finish (a worker was killed)
                import shutil

                shutil.rmtree(root)
            done.write_text(json.dumps(_run_short_campaign(root)))
    return root, json.loads(done.read_text())


def copy_store(src: Path, dst: Path, summary: dict) -> tuple[Path, dict]:
    """A copy of the store ``src`` at ``dst`` and ``summary`` with its paths into the store moved to it."""
    import json
    import shutil

    shutil.copytree(src, dst)
    text = json.dumps(summary).replace(json.dumps(str(src))[1:-1], json.dumps(str(dst))[1:-1])
    return dst, json.loads(text)
