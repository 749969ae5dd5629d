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


def test_report_figures_draw_from_the_stored_tables():
    """The report's pictures from the artefacts a design stores: the bounds table read back into
    the intervals exactly, the Nichols chart with python-control's grid and a shaded curve per
    design frequency, one panel per spec, the templates, Bode and the spec margins."""
    fam, spec = paper_family(), paper_spec()
    tpl = templates(fam, spec.omegas_rad_s, n_edge=40, n_interior=10, max_refine=0)
    b = bounds(tpl, spec, phase_step_deg=2.0)
    df = b.to_frame()
    for name in (*b.specs, "combined"):
        om, ph, arr = figures_design.intervals_from_frame(df, name)
        ref = b.intervals[name]
        assert np.array_equal(om, b.omegas_rad_s) and np.array_equal(ph, b.phases_deg)
        k = arr.shape[2]
        assert np.array_equal(arr, ref[:, :, :k], equal_nan=True) and np.isnan(ref[:, :, k:]).all()
    om, ph, arr = figures_design.intervals_from_frame(df, "combined")
    w = np.geomspace(om.min() / 10, om.max() * 10, 300)
    g = paper_g()
    loop = np.asarray(g(1j * w)).ravel() * fam.nominal_response(w)
    fig = figures_design.nichols_chart(om, ph, arr, w, loop)
    ax = fig.axes[0]
    grid_lines = [ln for ln in ax.lines if ln.get_linestyle() == ":"]
    assert len(grid_lines) > 10  # nichols_grid's closed-loop contours
    labels = {ln.get_label() for ln in ax.lines}
    assert {f"B({x:g} rad/s)" for x in om} <= labels and "L0 = G P0" in labels
    assert len(ax.collections) >= len(om)  # shaded bands and the design-frequency markers
    assert {t.get_text() for t in ax.texts} >= {f"{x:g}" for x in om}
    panels = figures_design.nichols_panels(om, ph, {s: figures_design.intervals_from_frame(df, s)[2]
                                                    for s in b.specs}, w, loop)
    assert [a.get_title() for a in panels.axes] == [s.replace("_", " ") for s in b.specs]
    assert figures_design.templates_figure(tpl.to_frame()).axes[0].collections
    samples = fam.samples(n_edge=4, n_interior=4, rng=np.random.default_rng(0))
    bode = figures_design.bode_loop(w, g, paper_f(), fam.response(w, samples), fam.nominal_response(w))
    assert {ln.get_label() for ln in bode.axes[0].lines} >= {"G [duty/N]", "F [-]", "L0 = G P0 [-]"}
    rep = check(fam, g, paper_f(), spec, n_omega=100, n_edge=6, n_interior=5, n_step_plants=10)
    margins = figures_design.spec_margins_figure(rep.per_frequency)
    assert [a.get_title() for a in margins.axes][:2] == ["|T| (robust stability)", "|S| (output disturbance)"]
