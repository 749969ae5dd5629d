"""Plant families from files: a family TOML (a plant expression in s over interval parameters, see
:mod:`workbench.design.family_text`) or a CSV of measured frequency responses.

A measured family is a CSV file given directly, or a TOML naming it::

    name = "measured"
    frf_csv = "responses.csv"         # relative to the TOML file
    nominal_experiment = "k50"        # optional; default the first experiment

The CSV has a header row: ``omega_rad_s`` and, per experiment ``E``, ``mag_E`` (linear) or
``mag_db_E`` with ``phase_deg_E`` or ``phase_rad_E``, or ``re_E`` and ``im_E`` (the plant's
unit, N per duty for this rig). ``#`` lines are comments.
"""

from __future__ import annotations

import csv
import hashlib
import tomllib
from pathlib import Path
from typing import Any

from workbench.pipelines.errors import PipelineError

#: What a family file may be called (anything else is a store reference).
FAMILY_SUFFIXES = (".toml", ".csv")


def is_family_file(ref: str) -> bool:
    """``ref`` names a family file (a ``.toml`` or ``.csv`` path), not a store version."""
    return Path(ref).suffix.lower() in FAMILY_SUFFIXES


def _frf_path(path: Path, d: dict) -> Path | None:
    if path.suffix.lower() == ".csv":
        return path
    if "frf_csv" not in d:
        return None
    rel = d["frf_csv"]
    if not isinstance(rel, str) or not rel:
        raise PipelineError(f"{path}: frf_csv = {rel!r} is not allowed: expected the path of a CSV file")
    return (path.parent / rel) if not Path(rel).is_absolute() else Path(rel)


def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise PipelineError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise PipelineError(f"{path}: not a text file") from None


def family_file_key(ref: str) -> dict[str, str]:
    """What identifies a family file in a cache key without building it: its name and the sha256
    of its bytes (and of the CSV it names)."""
    path = Path(ref)
    if not path.is_file():
        raise PipelineError(f"family {ref!r}: no such file (a family TOML or CSV, 'paper' or an identify version)")
    h = hashlib.sha256(path.read_bytes())
    if path.suffix.lower() == ".toml":
        csv_path = _frf_path(path, _read_toml(path))
        if csv_path is not None:
            if not csv_path.is_file():
                raise PipelineError(f"{path}: frf_csv {str(csv_path)!r}: no such file")
            h.update(b"\0csv\0" + csv_path.read_bytes())
    return {"family_file": path.name, "family_sha256": h.hexdigest()}


def read_frf_csv(path: Path) -> dict[str, Any]:
    """The columns of a response CSV as float arrays (header row first, ``#`` lines skipped)."""
    import numpy as np

    try:
        with path.open(newline="") as fh:
            rows = [r for r in csv.reader(line for line in fh if not line.lstrip().startswith("#")) if r]
    except (OSError, UnicodeDecodeError) as exc:
        raise PipelineError(f"{path}: cannot read ({exc})") from None
    if len(rows) < 3:
        raise PipelineError(f"{path}: expected a header row and at least two frequencies")
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        raise PipelineError(f"{path}: repeated column names in {header}")
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:]])
    except ValueError as exc:
        raise PipelineError(f"{path}: every value below the header must be a number ({exc})") from None
    if data.shape[1] != len(header):
        raise PipelineError(f"{path}: {data.shape[1]} values per row for {len(header)} columns")
    return {h: data[:, i] for i, h in enumerate(header)}


def load_family_file(ref: str):
    """(family, description) of a family TOML or CSV. Bad files and keys raise
    :class:`PipelineError` (a bad key or expression: :class:`workbench.design.SpecError` naming it;
    an unstable or improper plant: :class:`workbench.design.DesignError` with the reason)."""
    from workbench.design.family_text import family_from_dict, frf_family_from_columns

    path = Path(ref)
    info = {"source": "file", "file": path.name, **family_file_key(ref)}
    if path.suffix.lower() == ".csv":
        fam = frf_family_from_columns(read_frf_csv(path), name=path.stem)
        return fam, {**info, "kind": "frf", "experiments": list(fam.labels or ())}
    d = _read_toml(path)
    csv_path = _frf_path(path, d)
    if csv_path is not None:
        extra = set(d) - {"name", "frf_csv", "nominal_experiment"}
        if extra:
            raise PipelineError(f"{path}: {sorted(extra)[0]} is not allowed with frf_csv "
                                "(a measured family takes name, frf_csv, nominal_experiment)")
        fam = frf_family_from_columns(read_frf_csv(csv_path), name=str(d.get("name", path.stem)),
                                      nominal_experiment=d.get("nominal_experiment"))
        return fam, {**info, "kind": "frf", "experiments": list(fam.labels or ())}
    par = family_from_dict(d, default_name=path.stem)
    par.validate(par.samples(n_edge=6, n_interior=20))   # refuse an unstable interior plant up front
    return par, {**info, "kind": "parametric", "plant": d.get("plant"), "params": dict(par.param_ranges),
                 "nominal": par.nominal_params, "delay_s": d.get("delay_s")}
