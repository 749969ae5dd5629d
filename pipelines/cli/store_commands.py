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
    """Re-hash stored objects and check the catalog; exit code 1 if anything is wrong.

    Prints the problems found (if any) as a table, then one summary row."""
    report = state(ctx).store(create=False).verify(ref)
    if as_json:
        _echo_json(report.as_dict())
    else:
        findings = [("problem", f"{p['version']}/{p['artefact']}" if p["version"] else p["object"], p["problem"])
                    for p in report.problems]
        findings += [("not in the catalog", vid, "its manifest is an unreferenced object (gc would remove it; "
                      "`workbench rebuild --force` restores it)") for vid in report.lost_versions]
        if findings:
            emit_table(("finding", "where", "detail"), findings, title="verify: findings")
            blank_line()
        hint = "" if ref is not None else " (`workbench gc --dry-run` lists what gc would remove)"
        emit_table(("result", "versions", "artefacts", "checked", "unreferenced objects"),
                   [("ok" if report.ok else f"{len(report.problems)} problem(s)", report.n_versions,
                     report.n_artefacts, _size(report.n_bytes), "-" if ref is not None else len(report.unreferenced))],
                   title=f"verify {ref or 'the whole store'}{hint}",
                   right=("versions", "artefacts", "checked", "unreferenced objects"))
    if not report.ok:
        raise typer.Exit(1)


@app.command("gc")
def gc_command(
    ctx: typer.Context,
    dry_run: bool = typer.Option(False, "--dry-run", help="Only list what would be removed."),
    yes: bool = typer.Option(False, "--yes", help=f"Delete even more than {GC_CONFIRM_OBJECTS} objects or "
                             f"{GC_CONFIRM_FRACTION:.0%} of the store."),
    all_chunks: bool = typer.Option(False, "--all-chunks", help="Empty the sweep chunk cache, the chunks of "
                                    "published sweeps too (their versions keep every run; a later sweep over "
                                    "the same samples then recomputes them)."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Remove unreferenced objects, stale drafts left by crashed runs and unused sweep chunks.

    Refuses (deleting nothing) while the catalog is missing, empty or unreadable, and without
    ``--yes`` when it would delete more than 20 objects or more than 25 % of the store (not counting
    the objects of versions removed with ``workbench rm``). The sweep chunk cache
    (``cache/sweep-chunks``) loses the chunks no sweep version in the catalog holds (those of
    removed sweeps and of sweeps interrupted before they finished), or every chunk with
    ``--all-chunks``; it is left alone while a sweep runs. Prints one row per entry removed (or,
    with ``--dry-run``, to remove), then a summary row.
    """
    from workbench.pipelines.stages.sweep import gc_chunks

    limits = {} if yes else {"max_objects": GC_CONFIRM_OBJECTS, "max_fraction": GC_CONFIRM_FRACTION}
    store = state(ctx).store(create=False)
    report = store.gc(dry_run=dry_run, **limits)
    chunks = gc_chunks(store, all_chunks=all_chunks, dry_run=dry_run)
    if as_json:
        _echo_json({**report.as_dict(), "sweep_chunks": chunks.as_dict()})
        return
    verb = "would remove" if dry_run else "removed"
    rows = [("object", digest) for digest in report.objects]
    rows += [("temp", path) for path in report.temp]
    rows += [("sweep chunk", name) for name in chunks.chunks]
    if rows:
        emit_table(("kind", "entry"), rows, title=f"gc: {verb}")
        blank_line()
    emit_table(("action", "objects", "of objects", "temp entries", "sweep chunks", "chunks kept", "size"),
               [(verb, len(report.objects), report.n_objects_total, len(report.temp),
                 "in use" if chunks.in_use else len(chunks.chunks), chunks.n_kept,
                 _size(report.n_bytes + chunks.n_bytes))],
               title="gc" + (" (dry run)" if dry_run else ""),
               right=("objects", "of objects", "temp entries", "sweep chunks", "chunks kept", "size"))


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
    Prints one row per version (dependents first) and tag removed.
    """
    report = state(ctx).store(create=False).remove(ref, cascade=cascade, dry_run=dry_run)
    if as_json:
        _echo_json(report.as_dict())
        return
    verb = "would remove" if dry_run else "removed"
    title = f"rm: {verb}" + ("" if dry_run else " (their objects are now unreferenced: `workbench gc` removes them)")
    emit_table(("action", "kind", "entry"),
               [(verb, "version", vid) for vid in report.versions] + [(verb, "tag", name) for name in report.tags],
               title=title)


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
    not be recovered. Prints the findings (if any) as a table, then one summary row.
    """
    from workbench.datasets import Store
    from workbench.pipelines.stages import STAGE_PREFIXES

    report = Store.rebuild(state(ctx).store_root, stage_prefixes=STAGE_PREFIXES, force=force)
    if as_json:
        _echo_json(report.as_dict())
    else:
        findings = [("moved aside", path, "the old catalog") for path in report.moved_aside]
        findings += [("damaged object", d["object"], d["problem"]) for d in report.damaged]
        findings += [("not recovered", u["id"], u["why"]) for u in report.unproven]
        findings += [("tag lost", name, f"-> {vid} (version not recovered)") for name, vid in report.tags_lost.items()]
        findings += [("journal", "-", line) for line in report.problems]
        if findings:
            emit_table(("finding", "entry", "detail"), findings, title="rebuild: findings")
            blank_line()
        emit_table(("result", "versions", "tags", "objects", "not recovered", "removed with rm",
                    "unreferenced objects"),
                   [("rebuilt" if report.ok else "rebuilt with problems", len(report.versions), len(report.tags),
                     report.n_objects, len(report.unproven), len(report.removed), report.n_unreferenced)],
                   title="rebuild (`workbench gc` removes the unreferenced objects)",
                   right=("versions", "tags", "objects", "not recovered", "removed with rm", "unreferenced objects"))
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
