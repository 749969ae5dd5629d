"""Store commands: ``ls``, ``show``, ``lineage``, ``verify``, ``gc``, ``tag``.

Each resolves what it needs in the store, prints the result on stdout (a Rich table or tree, or
``--json``) and leaves logs to stderr. Store errors (unknown or ambiguous id, bad name, newer
catalog schema) become one line on stderr and exit code 1 through the group class in ``cli.py``.
"""

from __future__ import annotations

import json
import logging
from typing import Any

import typer
from rich.markup import escape
from rich.table import Table
from rich.tree import Tree

from workbench.pipelines.cli.app import app, state, stdout

log = logging.getLogger(__name__)


def _echo_json(obj: Any) -> None:
    typer.echo(json.dumps(obj, indent=2, sort_keys=True, default=str))


def _size(n_bytes: int) -> str:
    value = float(n_bytes)
    for unit in ("B", "kB", "MB", "GB"):
        if value < 1000 or unit == "GB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1000
    return f"{n_bytes} B"


@app.command("ls")
def ls_command(
    ctx: typer.Context,
    stage: str = typer.Option(None, "--stage", help="Only versions of this stage (acquire, identify, ...)."),
    as_json: bool = typer.Option(False, "--json", help="Print the catalog as JSON."),
) -> None:
    """List the versions in the store, oldest first."""
    df = state(ctx).store().catalog(stage=stage)
    if as_json:
        records = df.drop(columns=["created"]).assign(created=df["created"].map(lambda t: t.isoformat()))
        _echo_json(records.to_dict(orient="records"))
        return
    table = Table(show_edge=False, pad_edge=False)
    table.add_column("id", no_wrap=True, min_width=16, style="bold")
    table.add_column("stage", no_wrap=True)
    table.add_column("status", no_wrap=True)
    table.add_column("created (UTC)", no_wrap=True)
    table.add_column("size", justify="right", no_wrap=True)
    table.add_column("tags", min_width=8)
    for row in df.itertuples(index=False):
        tags = list(row.tags) + (["latest"] if row.latest else [])
        status = row.status if row.status == "complete" else f"[yellow]{row.status}[/]"
        table.add_row(row.id, row.stage, status, row.created.strftime("%Y-%m-%d %H:%M"),
                      _size(int(row.size_bytes)), escape(", ".join(tags)))
    stdout.print(table)
    if df.empty:
        log.warning("the store %s has no versions%s", state(ctx).store_root, f" of stage {stage}" if stage else "")


@app.command("show")
def show_command(
    ctx: typer.Context,
    ref: str = typer.Argument(..., metavar="ID", help="Version id, unique prefix, tag or latest:<stage>."),
    as_json: bool = typer.Option(False, "--json", help="Print as JSON."),
) -> None:
    """Show one version: key, status, inputs, tags and artefacts."""
    info = state(ctx).store().show(ref)
    if as_json:
        _echo_json(info)
        return
    head = Table.grid(padding=(0, 2))
    head.add_column(style="bold")
    head.add_column(overflow="fold")
    for key in ("id", "stage", "status", "reason", "created", "code_version", "attempt"):
        if info.get(key) is not None:
            head.add_row(key, escape(str(info[key])))
    head.add_row("params", escape(json.dumps(info["params"], sort_keys=True)))
    head.add_row("inputs", escape(", ".join(info["inputs"]) or "-"))
    head.add_row("used by", escape(", ".join(info["used_by"]) or "-"))
    head.add_row("tags", escape(", ".join(info["tags"] + (["latest"] if info["latest"] else [])) or "-"))
    stdout.print(head)
    table = Table(show_edge=False, pad_edge=False)
    table.add_column("artefact", no_wrap=True)
    table.add_column("size", justify="right", no_wrap=True)
    table.add_column("sha256", no_wrap=True)
    table.add_column("media type", overflow="fold")
    for a in info["artefacts"]:
        table.add_row(escape(a["name"]), _size(a["size"]), a["sha256"][:16], escape(a["media_type"]))
    stdout.print(table)


@app.command("lineage")
def lineage_command(
    ctx: typer.Context,
    ref: str = typer.Argument(..., metavar="ID", help="Version id, unique prefix, tag or latest:<stage>."),
    as_json: bool = typer.Option(False, "--json", help="Print the ancestors as JSON."),
) -> None:
    """Show a version and everything it was made from, as a tree."""
    df = state(ctx).store().lineage(ref)
    if as_json:
        records = df.assign(created=df["created"].map(lambda t: t.isoformat()))
        _echo_json(records.to_dict(orient="records"))
        return
    rows = {r.id: r for r in df.itertuples(index=False)}

    def label(vid: str) -> str:
        r = rows[vid]
        status = "" if r.status == "complete" else f" [yellow]{r.status}[/]"
        return f"[bold]{r.id}[/] {r.stage}{status}"

    def grow(node: Tree, vid: str, path: tuple[str, ...]) -> None:
        for parent in rows[vid].inputs:
            child = node.add(label(parent))
            if parent not in path:
                grow(child, parent, (*path, parent))

    root_id = df.iloc[0]["id"]
    tree = Tree(label(root_id))
    grow(tree, root_id, (root_id,))
    stdout.print(tree)


@app.command("verify")
def verify_command(
    ctx: typer.Context,
    ref: str = typer.Argument(None, metavar="[ID]", help="Only this version (default: the whole store)."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Re-hash stored objects and check the catalog; exit code 1 if anything is wrong."""
    report = state(ctx).store().verify(ref)
    if as_json:
        _echo_json(report.as_dict())
    else:
        for p in report.problems:
            where = f"{p['version']}/{p['artefact']}" if p["version"] else p["object"]
            stdout.print(f"[red]problem[/] {escape(where)}: {escape(p['problem'])}", highlight=False)
        verdict = "ok" if report.ok else f"{len(report.problems)} problem(s)"
        stdout.print(f"{verdict}: {report.n_versions} version(s), {report.n_artefacts} artefact(s), "
                     f"{_size(report.n_bytes)} checked", highlight=False)
    if not report.ok:
        raise typer.Exit(1)


@app.command("gc")
def gc_command(
    ctx: typer.Context,
    dry_run: bool = typer.Option(False, "--dry-run", help="Only list what would be removed."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Remove unreferenced objects and stale drafts left by crashed runs."""
    report = state(ctx).store().gc(dry_run=dry_run)
    if as_json:
        _echo_json(report.as_dict())
        return
    verb = "would remove" if dry_run else "removed"
    for digest in report.objects:
        stdout.print(f"{verb} object {digest}", highlight=False)
    for path in report.temp:
        stdout.print(f"{verb} temp {escape(path)}", highlight=False)
    stdout.print(f"{verb} {len(report.objects)} object(s) and {len(report.temp)} temp entr(y/ies), "
                 f"{_size(report.n_bytes)}", highlight=False)


@app.command("tag")
def tag_command(
    ctx: typer.Context,
    ref: str = typer.Argument(..., metavar="ID", help="Version id, unique prefix, tag or latest:<stage>."),
    name: str = typer.Argument(..., metavar="NAME", help="Tag name, e.g. baseline."),
    move: bool = typer.Option(False, "--move", help="Move the tag if it already points elsewhere."),
) -> None:
    """Give a version a name (e.g. ``baseline``) usable wherever an id is."""
    vid = state(ctx).store().tag(ref, name, move=move)
    stdout.print(f"{escape(name)} -> {vid}", highlight=False)
