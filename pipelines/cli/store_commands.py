"""Store commands: ``ls``, ``show``, ``lineage``, ``verify``, ``gc``, ``tag``, ``rm``, ``rebuild``, ``export-file``.

Each resolves what it needs in the store, prints the result on stdout (a Rich table or tree, or
``--json``) and leaves logs to stderr. Store errors (unknown or ambiguous id, bad name, newer
catalog schema, no store at the path, a lost catalog) become one line on stderr and exit code 1
through the group class in ``cli.py``. None of these commands creates a store.

Nothing is deleted that cannot be rebuilt: every command refuses a store whose catalog is missing
or empty while ``objects/`` holds objects (``workbench rebuild`` reconstructs it from the
manifests), and ``gc`` asks for ``--yes`` before deleting more than a healthy store leaves behind.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import typer
from rich.markup import escape
from rich.tree import Tree

from workbench.pipelines.cli.app import app, state, stdout
from workbench.pipelines.cli.output import blank_line, emit_json, emit_table, is_terminal

#: ``gc`` without ``--yes`` refuses to delete more objects than this, or more than this share of the store.
GC_CONFIRM_OBJECTS = 20
GC_CONFIRM_FRACTION = 0.25

log = logging.getLogger(__name__)


def _echo_json(obj: Any) -> None:
    emit_json(obj, sort_keys=True)  # strict: NaN/inf as null, other objects as their str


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
    df = state(ctx).store(create=False).catalog(stage=stage)
    if as_json:
        records = df.drop(columns=["created"]).assign(created=df["created"].map(lambda t: t.isoformat()))
        _echo_json(records.to_dict(orient="records"))
        return
    emit_table(("id", "stage", "status", "created (UTC)", "size", "tags"),
               [(row.id, row.stage, row.status, row.created.strftime("%Y-%m-%d %H:%M"), _size(int(row.size_bytes)),
                 ", ".join(list(row.tags) + (["latest"] if row.latest else [])))
                for row in df.itertuples(index=False)],
               right=("size",))
    if df.empty:
        log.warning("the store %s has no versions%s", state(ctx).store_root, f" of stage {stage}" if stage else "")


@app.command("show")
def show_command(
    ctx: typer.Context,
    ref: str = typer.Argument(..., metavar="ID", help="Version id, unique prefix, tag or latest:<stage>."),
    as_json: bool = typer.Option(False, "--json", help="Print as JSON."),
) -> None:
    """Show one version: key, status, inputs, tags and artefacts."""
    info = state(ctx).store(create=False).show(ref)
    if as_json:
        _echo_json(info)
        return
    fields = [(key, info[key]) for key in ("id", "stage", "status", "reason", "created", "code_version", "attempt")
              if info.get(key) is not None]
    fields += [("params", json.dumps(info["params"], sort_keys=True)), ("inputs", ", ".join(info["inputs"]) or "-"),
               ("used by", ", ".join(info["used_by"]) or "-"),
               ("tags", ", ".join(info["tags"] + (["latest"] if info["latest"] else [])) or "-")]
    emit_table(("field", "value"), fields, title=f"version {info['id']}")
    blank_line()  # piped: two tab-separated blocks, the version's fields then its artefacts
    emit_table(("artefact", "size", "sha256", "media type"),
               [(a["name"], _size(a["size"]), a["sha256"][:16], a["media_type"]) for a in info["artefacts"]],
               title=f"artefacts of {info['id']}", right=("size",))


@app.command("lineage")
def lineage_command(
    ctx: typer.Context,
    ref: str = typer.Argument(..., metavar="ID", help="Version id, unique prefix, tag or latest:<stage>."),
    as_json: bool = typer.Option(False, "--json", help="Print the ancestors as JSON."),
) -> None:
    """Show a version and everything it was made from, as a tree."""
    df = state(ctx).store(create=False).lineage(ref)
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
    if not is_terminal():  # piped: one row per version, never a wrapped tree
        emit_table(("id", "stage", "status", "depth", "inputs"),
                   [(r.id, r.stage, r.status, r.depth, ",".join(r.inputs)) for r in df.itertuples(index=False)],
                   title=f"lineage of {root_id}", right=("depth",))
        return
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
    report = state(ctx).store(create=False).verify(ref)
    if as_json:
        _echo_json(report.as_dict())
    else:
        for p in report.problems:
            where = f"{p['version']}/{p['artefact']}" if p["version"] else p["object"]
            stdout.print(f"[red]problem[/] {escape(where)}: {escape(p['problem'])}", highlight=False)
        for vid in report.lost_versions:
            stdout.print(f"[yellow]not in the catalog[/] {escape(vid)}: its manifest is an unreferenced "
                         "object (gc would remove it; `workbench rebuild --force` restores it)", highlight=False)
        verdict = "ok" if report.ok else f"{len(report.problems)} problem(s)"
        stdout.print(f"{verdict}: {report.n_versions} version(s), {report.n_artefacts} artefact(s), "
                     f"{_size(report.n_bytes)} checked", highlight=False)
        if ref is None:
            stdout.print(f"{len(report.unreferenced)} object(s) no version references "
                         "(`workbench gc --dry-run` lists what gc would remove)", highlight=False)
    if not report.ok:
        raise typer.Exit(1)


@app.command("gc")
def gc_command(
    ctx: typer.Context,
    dry_run: bool = typer.Option(False, "--dry-run", help="Only list what would be removed."),
    yes: bool = typer.Option(False, "--yes", help=f"Delete even more than {GC_CONFIRM_OBJECTS} objects or "
                             f"{GC_CONFIRM_FRACTION:.0%} of the store."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Remove unreferenced objects and stale drafts left by crashed runs.

    Refuses (deleting nothing) while the catalog is missing, empty or unreadable, and without
    ``--yes`` when it would delete more than 20 objects or more than 25 % of the store (not counting
    the objects of versions removed with ``workbench rm``).
    """
    limits = {} if yes else {"max_objects": GC_CONFIRM_OBJECTS, "max_fraction": GC_CONFIRM_FRACTION}
    report = state(ctx).store(create=False).gc(dry_run=dry_run, **limits)
    if as_json:
        _echo_json(report.as_dict())
        return
    verb = "would remove" if dry_run else "removed"
    for digest in report.objects:
        stdout.print(f"{verb} object {digest}", highlight=False)
    for path in report.temp:
        stdout.print(f"{verb} temp {escape(path)}", highlight=False)
    stdout.print(f"{verb} {len(report.objects)} of {report.n_objects_total} object(s) and "
                 f"{len(report.temp)} temp entr(y/ies), {_size(report.n_bytes)}", highlight=False)


@app.command("rm")
def rm_command(
    ctx: typer.Context,
    ref: str = typer.Argument(..., metavar="ID", help="Version id, unique prefix, tag or latest:<stage>."),
    cascade: bool = typer.Option(False, "--cascade", help="Also remove every version made from it."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Only list what would be removed."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Remove a version from the catalog; its objects are then garbage for ``workbench gc``.

    Refused while other versions were made from it, unless ``--cascade`` (which lists them all).
    """
    report = state(ctx).store(create=False).remove(ref, cascade=cascade, dry_run=dry_run)
    if as_json:
        _echo_json(report.as_dict())
        return
    verb = "would remove" if dry_run else "removed"
    for vid in report.versions:
        stdout.print(f"{verb} {vid}", highlight=False)
    for name in report.tags:
        stdout.print(f"{verb} tag {escape(name)}", highlight=False)
    if not dry_run:
        stdout.print("their objects are now unreferenced: `workbench gc` removes them", highlight=False)


@app.command("rebuild")
def rebuild_command(
    ctx: typer.Context,
    force: bool = typer.Option(False, "--force", help="Rebuild even a readable catalog that holds versions "
                               "(it is moved aside); stop every other workbench on this store first."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Reconstruct a missing, empty or unreadable catalog from the manifests in the objects.

    Every object is re-hashed; versions whose manifest, artefacts or inputs cannot be proven are
    listed, never invented. Tags come from the store's journal (stores older than the journal lose
    their tags). The old catalog file is moved aside, not deleted. Exit code 1 if anything could
    not be recovered.
    """
    from workbench.datasets import Store
    from workbench.pipelines.stages import STAGE_PREFIXES

    report = Store.rebuild(state(ctx).store_root, stage_prefixes=STAGE_PREFIXES, force=force)
    if as_json:
        _echo_json(report.as_dict())
    else:
        for path in report.moved_aside:
            stdout.print(f"moved the old catalog aside: {escape(path)}", highlight=False)
        for d in report.damaged:
            stdout.print(f"[red]damaged object[/] {d['object']}: {escape(d['problem'])}", highlight=False)
        for u in report.unproven:
            stdout.print(f"[red]not recovered[/] {escape(u['id'])}: {escape(u['why'])}", highlight=False)
        for name, vid in report.tags_lost.items():
            stdout.print(f"[yellow]tag lost[/] {escape(name)} -> {escape(vid)} (version not recovered)",
                         highlight=False)
        for line in report.problems:
            stdout.print(f"[yellow]journal[/] {escape(line)}", highlight=False)
        stdout.print(f"rebuilt: {len(report.versions)} version(s) and {len(report.tags)} tag(s) from "
                     f"{report.n_objects} object(s); {len(report.unproven)} manifest(s) not recovered, "
                     f"{len(report.removed)} removed with rm; {report.n_unreferenced} object(s) are "
                     "unreferenced (`workbench gc` would remove them)", highlight=False)
    if not report.ok:
        raise typer.Exit(1)


@app.command("tag")
def tag_command(
    ctx: typer.Context,
    ref: str = typer.Argument(..., metavar="ID", help="Version id, unique prefix, tag or latest:<stage>."),
    name: str = typer.Argument(..., metavar="NAME", help="Tag name, e.g. baseline."),
    move: bool = typer.Option(False, "--move", help="Move the tag if it already points elsewhere."),
    as_json: bool = typer.Option(False, "--json", help="Print the tag and its version as JSON."),
) -> None:
    """Give a version a name (e.g. ``baseline``) usable wherever an id is."""
    vid = state(ctx).store(create=False).tag(ref, name, move=move)
    if as_json:
        _echo_json({"tag": name, "version_id": vid})
        return
    stdout.print(f"{escape(name)} -> {vid}", highlight=False)


@app.command("export-file")
def export_file_command(
    ctx: typer.Context,
    ref: str = typer.Argument(..., metavar="ID", help="Version id, unique prefix, tag or latest:<stage>."),
    name: str = typer.Argument(..., metavar="NAME", help="Artefact name (recording.mcap, or recording, "
                               "models, ...); RECORDING.layout for a recording's Foxglove layout."),
    out: Path = typer.Option(..., "--out", "-o", help="File to write, or a folder to write it into by name."),
    layout: bool = typer.Option(False, "--layout", help="Write the Foxglove layout attached to recording NAME."),
    force: bool = typer.Option(False, "--force", help="Replace the file if it exists."),
    as_json: bool = typer.Option(False, "--json", help="Print what was written as JSON."),
) -> None:
    """Write one artefact of a version to a file with its proper extension.

    Recordings are `.mcap` (open them in Foxglove; `NAME.layout` or `--layout` writes the layout
    stored with them, to import in Foxglove: Layouts -> Import), tables `.parquet`, documents
    `.json`, figures `.png`/`.svg`. An unknown NAME lists the names the version has; an existing
    file is kept unless `--force`. The bytes are checked against the catalog on the way.
    """
    from workbench.datasets import LAYOUT_SUFFIX

    if layout and not name.endswith(LAYOUT_SUFFIX):
        name = name.removesuffix(".mcap") + LAYOUT_SUFFIX
    report = state(ctx).store(create=False).export_file(ref, name, out, overwrite=force)
    if as_json:
        _echo_json(report.as_dict())
        return
    typer.echo(report.path)
