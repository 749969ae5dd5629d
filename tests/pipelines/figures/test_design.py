"""Smoke tests of the design pictures: they draw from the result objects."""

import io

import numpy as np
from matplotlib.figure import Figure

from workbench.design import bounds, check, templates
from workbench.design.paper import paper_f, paper_family, paper_g, paper_spec
from workbench.pipelines.figures import design as figures_design


def test_figures_draw():
    fam, spec = paper_family(), paper_spec()
    tpl = templates(fam, spec.omegas_rad_s, n_edge=40, n_interior=10, max_refine=0)
    b = bounds(tpl, spec, phase_step_deg=2.0)
    rep = check(fam, paper_g(), paper_f(), spec, n_omega=100, n_edge=6, n_interior=5, n_step_plants=10)
    figs = [figures_design.nichols_bounds(b, paper_g(), fam),
            figures_design.closed_loop_envelopes(rep, with_prefilter=False),
            figures_design.closed_loop_envelopes(rep, with_prefilter=True),
            figures_design.step_envelope(rep)]
    for fig in figs:
        assert isinstance(fig, Figure)
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        assert buf.getbuffer().nbytes > 1000
    ax = figs[0].axes[0]
    assert ax.get_xlim() == (-360.0, 0.0)
    assert len(ax.lines) > len(spec.omegas_rad_s)
    assert np.isfinite(rep.curves["step_y_max"]).all()
