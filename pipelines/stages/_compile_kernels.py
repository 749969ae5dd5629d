"""The background process of :mod:`workbench.pipelines.stages.warmup`: compile the design's bound
kernels and the closed-loop batch kernel into numba's cache (``python -m`` this module)."""

from __future__ import annotations


def compile_kernels() -> None:
    """Call every kernel of :data:`workbench.pipelines.stages.warmup.KERNELS` with the argument
    types of a real design and validation, so that numba caches them, in the order the campaign
    needs them: the bounds of a small problem (the paper's family at two frequencies, every spec)
    and the loop shaping's stability tests, then ``design`` is printed; a short closed-loop batch
    (the paper's G/F and a PID, 0.2 s), then ``validate``."""
    import numpy as np

    from workbench.design import QftController, bounds, discretise_filter, templates
    from workbench.design.loopshape_objective import _first_stable, _stable_rows
    from workbench.design.paper import paper_f, paper_family, paper_g, paper_spec
    from workbench.design.pid import PidController
    from workbench.rig import RigParams
    from workbench.rig.base import ExportsStateSpace
    from workbench.rig.closed_loop import LoopCase, run_closed_loop_batch

    spec = paper_spec()
    w = sorted(spec.omegas_rad_s)
    tpl = templates(paper_family(), [w[0], w[-1]], n_edge=20, n_interior=10, max_refine=0)
    bounds(tpl, spec)
    _stable_rows(np.ones((2, 3)), np.ones((2, 4)), np.ones((1, 2)), np.ones((1, 3)), 0.1)
    _first_stable(np.ones(3), np.ones(4), np.ones(2), np.ones((1, 2)), np.ones((1, 3)), 0.1)
    print("design", flush=True)   # the design stage may start (warmup.wait("design"))
    p = RigParams()
    lim = (p.duty_min, p.duty_max)
    controllers: list[ExportsStateSpace] = [
        QftController(discretise_filter(paper_g(), p.ts_s), discretise_filter(paper_f(), p.ts_s), duty_limits=lim),
        PidController.from_paper("pid75", p.ts_s, duty_limits=lim)]
    run_closed_loop_batch([LoopCase(p, c, np.full(20, 5000.0), 5000.0) for c in controllers])
    print("validate", flush=True)


if __name__ == "__main__":
    compile_kernels()
