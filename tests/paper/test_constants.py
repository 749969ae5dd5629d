"""workbench.paper: the seed paper's numbers, readable from every package at no import cost."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np

import workbench.paper as paper
from workbench.design import paper as design_paper

SOURCE = Path(paper.__file__)


def test_importing_the_constants_loads_no_numpy_and_no_other_workbench_package():
    code = ("import sys, workbench.paper as p\n"
            "assert p.PAPER_PIDS['pid75'].gains_si()\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('numpy', 'scipy', 'control') "
            "or (m.startswith('workbench.') and m != 'workbench.paper'))\n"
            "print(','.join(bad))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"importing workbench.paper loaded: {out.stdout}"


def test_the_module_imports_only_the_standard_library_dataclasses():
    imported = set()
    for node in ast.walk(ast.parse(SOURCE.read_text())):
        if isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "no relative imports"
            imported.add(node.module or "")
    assert imported <= {"__future__", "dataclasses"}, imported


def test_every_name_is_re_exported_by_the_design_module_as_the_same_object():
    assert paper.__all__
    for name in paper.__all__:
        assert getattr(design_paper, name) is getattr(paper, name), name
        assert name in design_paper.__all__, name


def test_plain_float_conversions_equal_the_numpy_conversions_bit_for_bit():
    for pid in paper.PAPER_PIDS.values():
        assert pid.gains_si() == tuple(float(design_paper.controller_gain_paper_to_si(g))
                                       for g in (pid.kp, pid.ki, pid.kd))
    ladder = design_paper.force_paper_to_n(np.array(paper.PAPER_LADDER_PAPER_UNITS))
    assert paper.PAPER_LADDER_N == tuple(float(v) for v in ladder)
    assert paper.PAPER_PRELOAD_N == float(design_paper.force_paper_to_n(paper.PAPER_PRELOAD_PAPER_UNITS))
    assert paper.PAPER_PRELOAD_N == 5000.0 and paper.PAPER_LADDER_N == (2000.0, 4000.0, 6000.0, 8000.0)


def test_the_transfer_functions_are_built_from_the_constants():
    tu, tl, f = design_paper.paper_tu(), design_paper.paper_tl(), design_paper.paper_f()
    assert tuple(tu.num[0][0]) == paper.PAPER_TU_NUM and tuple(tu.den[0][0]) == paper.PAPER_TU_DEN
    assert tuple(tl.num[0][0]) == paper.PAPER_TL_NUM and tuple(tl.den[0][0]) == paper.PAPER_TL_DEN
    assert tuple(f.num[0][0]) == paper.PAPER_F_NUM and tuple(f.den[0][0]) == paper.PAPER_F_DEN
    # Tu and Tl are unit-gain tracking models; F is a unit-gain prefilter
    for sys_ in (tu, tl, f):
        assert float(np.real(sys_.dcgain())) == 1.0


def test_the_rig_side_reads_the_paper_numbers_from_here():
    from workbench.rig.signals import prbs_info
    from workbench.rig.valve import ValveParams

    assert ValveParams().relief_pressure_pa == paper.PAPER_RELIEF_PRESSURE_PA == 150e5
    info = prbs_info()
    assert info.n_bits == paper.PAPER_PRBS_N_BITS and info.period_bits == 255
