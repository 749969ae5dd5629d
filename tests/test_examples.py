"""The classical QFT problems of ``examples/``: each family TOML and spec TOML is designed
(templates, bounds, loop shaping, prefilter) and the design passes the dense check over the family.

Each example is designed with its natural (textbook) gains and the structure its README names:
the default one (``paper``) unless stated. Kept fast with coarse templates (40 points per box
edge, no refinement) and a reduced ``fast`` loop-shaping search; the check is the full one (600
frequencies, the family's edges and 100 interior plants, the step responses)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.design import CheckGrid, Spec, bounds, loopshape, prefilter, templates, tf_coeffs
from workbench.design.loopshape_objective import INFEASIBLE
from workbench.pipelines.io.families import load_family_file

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
NAMES = ("parametric_second_order", "integrator_tracking", "delay_first_order")
#: The loop-shaping structure of each example (its README says why when it is not the default).
STRUCTURES = {"parametric_second_order": "pi_lead", "integrator_tracking": None, "delay_first_order": None}


def test_every_example_folder_has_its_files():
    assert sorted(p.name for p in EXAMPLES.iterdir() if p.is_dir()) == sorted(NAMES)
    for name in NAMES:
        readme = (EXAMPLES / name / "README.md").read_text()
        assert "Source" in readme and "workbench design" in readme
        structure = STRUCTURES[name]
        assert (structure is None) == ("--structure" not in readme), name
        if structure is not None:
            assert f"--structure {structure}" in readme


def _design(name: str):
    family, info = load_family_file(str(EXAMPLES / name / "family.toml"))
    spec = Spec.from_toml(EXAMPLES / name / "spec.toml")
    tpl = templates(family, spec.omegas_rad_s, n_edge=40, n_interior=20, max_refine=0)
    bnd = bounds(tpl, spec)
    structure = {} if STRUCTURES[name] is None else {"structure": STRUCTURES[name]}
    shaped = loopshape(bnd, family, spec, method="fast", fast_options={"n_init": 256, "n_starts": 4, "n_iter": 30},
                       **structure)
    pf = prefilter(family, shaped.G, spec, grid=CheckGrid.of(family, spec)) if spec.tracking is not None else None
    return family, spec, info, shaped, pf


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_an_example_is_designed_and_passes_the_check(name, tmp_path):
    family, spec, info, shaped, pf = _design(name)
    assert info["kind"] == "parametric"
    assert shaped.structure == (STRUCTURES[name] or "paper")
    # the natural gains: the designed loop needs costs of feedback far above the objective's
    # infeasibility offset (1e3) for the integrator; it is designed all the same
    if name == "integrator_tracking":
        assert shaped.cost > INFEASIBLE
    assert shaped.check is not None and shaped.check.passed, [r.spec for r in shaped.check.failed()]
    final = pf.check if pf is not None else shaped.check      # G and F, or G alone (no tracking spec)
    assert final is not None and final.passed, [(r.spec, r.value, r.limit) for r in final.failed()]
    rows = {r.spec for r in final.rows if r.checked}
    assert {"robust_stability", "sensitivity", "closed_loop_stability"} <= rows
    if spec.tracking is not None:
        assert {"tracking", "step_envelope"} <= rows
    if name == "delay_first_order":   # the delay is in the responses: the nominal phase falls by omega tau
        w = np.array([1.0, 5.0])
        rational = family.rational_polys({k: np.array([v]) for k, v in family.nominal_params.items()})
        s = 1j * w
        p_rat = np.polyval(rational[0][0], s) / np.polyval(rational[1][0], s)
        tau = family.nominal_params["tau"]
        np.testing.assert_allclose(family.nominal_response(w), p_rat * np.exp(-s * tau), rtol=1e-12)
    # the designed G and F as a controller TOML pass `workbench design check` on the command line
    g_num, g_den = tf_coeffs(shaped.G)
    text = f"[G]\nnum = {g_num.tolist()}\nden = {g_den.tolist()}\n"
    if pf is not None:
        f_num, f_den = tf_coeffs(pf.F)
        text += f"[F]\nnum = {f_num.tolist()}\nden = {f_den.tolist()}\n"
    g = tmp_path / "controller.toml"
    g.write_text(text)
    r = subprocess.run([sys.executable, "-m", "workbench.pipelines", "--store", str(tmp_path / "store"), "design",
                        "check", "--family", str(EXAMPLES / name / "family.toml"), "--spec",
                        str(EXAMPLES / name / "spec.toml"), "--controller", str(g), "--json"],
                       capture_output=True, text=True, timeout=600, env={**os.environ})
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["passed"] is True


@pytest.mark.slow
def test_a_faster_decay_rate_designs_the_parametric_example_with_the_default_structure(tmp_path):
    """``--min-decay-rate`` (``[design] min_decay_rate_1_s``): the intent the default (4.95 / the
    settling time) sets too slow for this plant; with 2.5 1/s the default structure passes. The
    option enters the version's key only when given; a negative rate is refused by name."""
    name = "parametric_second_order"
    base = [sys.executable, "-m", "workbench.pipelines", "--store", str(tmp_path / "store"), "-q"]
    args = ["design", "new", str(EXAMPLES / name / "family.toml"), "--spec", str(EXAMPLES / name / "spec.toml")]
    r = subprocess.run(base + args + ["--min-decay-rate", "2.5", "--json"], capture_output=True, text=True,
                       timeout=900, env={**os.environ})
    assert r.returncode == 0, r.stderr
    (res,) = json.loads(r.stdout)
    assert res["status"] == "complete" and res["label"] == ""     # no "check failed: ..." label
    shown = json.loads(subprocess.run(base + ["show", res["id"], "--json"], capture_output=True, text=True,
                                      timeout=120).stdout)
    assert shown["params"]["min_decay_rate_1_s"] == 2.5 and shown["params"]["structure"] == "paper"
    from workbench.datasets import Store

    v = Store(tmp_path / "store").load(res["id"])
    assert v.manifest["loopshape"]["min_decay_rate_1_s"] == 2.5 and v.manifest["passed"] is True
    bad = subprocess.run(base + args + ["--min-decay-rate", "-1"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and "min_decay_rate_1_s = -1.0 is out of range" in bad.stderr
