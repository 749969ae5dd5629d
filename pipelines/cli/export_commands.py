"""``workbench export``: a designed controller in the form a rig's software takes.

The controller of a design version (or ``paper``: the published G and F at 0.01 s) is realised as
:class:`~workbench.design.QftController` with the given duty limits and written as JSON (the
version's ``controller.json``), MATLAB ``.mat``, C99 (a header and a source), IEC 61131-3
Structured Text or a python-control script (:mod:`workbench.design.export`).
"""

from __future__ import annotations

from pathlib import Path

import typer

from workbench.pipelines.cli.app import app, state
from workbench.pipelines.cli.output import dumps, emit_json
from workbench.pipelines.errors import PipelineError

_FORMATS = ("json", "mat", "c", "st", "python-control")


def _controller_json(ctx: typer.Context, design_id: str) -> tuple[str, dict]:
    if design_id == "paper":
        from workbench.design import controller_dict
        from workbench.design.paper import paper_f, paper_g

        return "paper", controller_dict(paper_g(), paper_f(), 0.01)
    from workbench.pipelines.stages.design import design_version

    v = design_version(state(ctx).store(create=False), design_id)
    return v.id, v.json["controller"]


@app.command("export")
def export_command(
    ctx: typer.Context,
    design_id: str = typer.Argument(..., help="A design version (id, prefix, tag such as latest:design) or `paper`."),
    fmt: str = typer.Option("json", "--format", "-f", help=f"One of {', '.join(_FORMATS)}."),
    out: Path = typer.Option(None, "--output", "-o",
                             help="File to write (for `c`: the .c file; its .h goes beside it). "
                                  "Default: controller.<suffix> in the current folder."),
    name: str = typer.Option("qft", "--name", help="Identifier of the C functions / ST function block."),
    duty_min: float = typer.Option(None, "--duty-min", help="Lowest duty (default: the rig's, -1)."),
    duty_max: float = typer.Option(None, "--duty-max", help="Highest duty (default: the rig's, 1)."),
    no_anti_windup: bool = typer.Option(False, "--no-anti-windup", help="The plain filter, then clipped."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing files."),
    as_json: bool = typer.Option(False, "--json", help="Print what was written as JSON."),
) -> None:
    """Export a designed controller: JSON, MATLAB .mat, C99, IEC 61131-3 Structured Text, python-control.

    Units in every file: set-point and measured force in N, duty a fraction, sample period in s;
    G in duty per N, F unit-free."""
    from workbench.design import DiscreteFilter, QftController
    from workbench.design import export as ex
    from workbench.rig import RigParams

    if fmt not in _FORMATS:
        raise typer.BadParameter(f"{fmt!r}: one of {', '.join(_FORMATS)}", param_hint="--format")
    vid, cj = _controller_json(ctx, design_id)
    rp = RigParams()
    lo = rp.duty_min if duty_min is None else duty_min
    hi = rp.duty_max if duty_max is None else duty_max
    f_d = DiscreteFilter.from_dict(cj["F"]["discrete"]) if "F" in cj else None
    ctrl = QftController(DiscreteFilter.from_dict(cj["G"]["discrete"]), f_d, duty_limits=(lo, hi),
                         anti_windup=not no_anti_windup)
    suffix = ex.FORMATS[fmt][-1]
    target = Path(out) if out is not None else Path(f"controller{suffix}")
    files: dict[Path, bytes | str | dict] = {}
    if fmt == "json":
        files[target] = dumps({**cj, "duty_limits": [lo, hi], "anti_windup": not no_anti_windup,
                               "source": vid, "units_io": ex.UNITS}) + "\n"
    elif fmt == "mat":
        files[target] = ex.to_mat_dict(cj, ctrl)
    elif fmt == "c":
        texts = ex.to_c(ctrl, name, basename=target.stem)
        files[target.with_suffix(".h")] = texts[f"{target.stem}.h"]
        files[target.with_suffix(".c")] = texts[f"{target.stem}.c"]
    elif fmt == "st":
        files[target] = ex.to_structured_text(ctrl, name if name != "qft" else "FB_Qft")
    else:
        files[target] = ex.to_python_control(cj)
    existing = [str(p) for p in files if p.exists()]
    if existing and not force:
        raise PipelineError(f"{', '.join(existing)} exists; pass --force to overwrite")
    for path, content in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, dict):
            from scipy.io import savemat

            savemat(path, content)
        elif isinstance(content, str):
            path.write_text(content)
        else:
            path.write_bytes(content)
    written = [str(p) for p in files]
    if as_json:
        emit_json({"source": vid, "format": fmt, "files": written, "duty_limits": [lo, hi]})
    else:
        for p in written:
            typer.echo(p)
