"""A hand-written controller: G (and optionally the prefilter F) in a TOML file.

::

    [G]
    num = [2.0, 10.0]          # or zeros = [...], poles = [...], gain = ...
    den = [0.01, 1.0, 0.0]
    # ts_s = 0.01             # present: discrete-time coefficients in z
    [F]                        # optional prefilter, same keys
    num = [1.0]
    den = [1.0]

Coefficients are highest power first (of s, or of z when ``ts_s`` is given). ``zeros``/``poles``
are roots (a real number, or ``[re, im]`` for a complex pair: its conjugate is added), ``gain``
the factor k of k prod(x - z_i) / prod(x - p_i). Units: G from force error (N) to duty, F
unit-free. G and F must have the same ``ts_s`` (or both none).

Where continuous time is needed (the dense check, the continuous part of ``controller.json``)
a discrete controller is converted by the **inverse Tustin** (bilinear) map
``z = (1 + s ts/2) / (1 - s ts/2)``, exact as an algebraic map: its Tustin discretisation at the
same ``ts_s`` gives back the file's coefficients, and its response at omega equals the discrete
one at the warped frequency (2/ts) atan(omega ts/2). The coefficients that run on a rig
(``validate``, ``export``) are the file's own. A continuous controller is discretised by Tustin
at the rig's sample period, as designed controllers are.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.pipelines.errors import CampaignError, PipelineError

_KEYS = ("num", "den", "zeros", "poles", "gain", "ts_s")


def is_controller_file(ref: str) -> bool:
    """``ref`` names a controller TOML (not ``paper`` or a store version)."""
    return Path(ref).suffix.lower() == ".toml"


def controller_file_key(ref: str) -> dict[str, str]:
    path = Path(ref)
    if not path.is_file():
        raise PipelineError(f"controller {ref!r}: no such file (a controller TOML, 'paper' or a design version)")
    return {"controller_file": path.name, "controller_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def _numbers(where: str, value: object, *, allow_pairs: bool = False) -> list:
    if not isinstance(value, list) or (not value and not allow_pairs):
        raise CampaignError(f"{where} = {value!r} is not allowed: expected a "
                            f"{'list of roots' if allow_pairs else 'non-empty list of coefficients'}")
    out: list = []
    for v in value:
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
        elif allow_pairs and isinstance(v, list) and len(v) == 2 and all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v):
            out.extend([complex(v[0], v[1]), complex(v[0], -v[1])] if v[1] != 0 else [float(v[0])])
        else:
            what = "a real root or [re, im]" if allow_pairs else "finite numbers"
            raise CampaignError(f"{where} = {value!r} is not allowed: expected {what}")
    return out


def _polys(name: str, d: object) -> tuple[list[float], list[float], float | None]:
    """(num, den, ts_s) of the table ``d`` of G or F."""
    import numpy as np

    if not isinstance(d, dict):
        raise CampaignError(f"{name} = {d!r} is not allowed: expected a table with num/den or zeros/poles/gain")
    for key in d:
        if key not in _KEYS:
            raise CampaignError(f"{name}.{key} is not allowed: expected one of the keys {', '.join(_KEYS)}")
    ts = d.get("ts_s")
    if ts is not None and (isinstance(ts, bool) or not isinstance(ts, int | float) or not 0 < ts <= 10
                           or not math.isfinite(ts)):
        raise CampaignError(f"{name}.ts_s = {ts!r} is not allowed: expected a sample period in (0, 10] s")
    has_tf, has_zpk = ("num" in d or "den" in d), any(k in d for k in ("zeros", "poles", "gain"))
    if has_tf == has_zpk:
        raise CampaignError(f"{name}: give num and den, or zeros, poles and gain (not both, not neither)")
    if has_tf:
        for key in ("num", "den"):
            if key not in d:
                raise CampaignError(f"{name}.{key} is missing: give both num and den")
        num = np.trim_zeros(np.asarray(_numbers(f"{name}.num", d["num"])), "f")
        den = np.trim_zeros(np.asarray(_numbers(f"{name}.den", d["den"])), "f")
        if len(den) == 0:
            raise CampaignError(f"{name}.den = {d['den']!r} is not allowed: expected a non-zero polynomial")
        if len(num) == 0:
            raise CampaignError(f"{name}.num = {d['num']!r} is not allowed: expected a non-zero polynomial")
    else:
        gain = d.get("gain")
        if gain is None or isinstance(gain, bool) or not isinstance(gain, int | float) or not math.isfinite(gain) \
                or gain == 0:
            raise CampaignError(f"{name}.gain = {gain!r} is not allowed: expected a finite non-zero number")
        zeros = _numbers(f"{name}.zeros", d.get("zeros", []), allow_pairs=True)
        poles = _numbers(f"{name}.poles", d.get("poles", []), allow_pairs=True)
        num = float(gain) * np.real(np.poly(zeros)) if zeros else np.array([float(gain)])
        den = np.real(np.poly(poles)) if poles else np.array([1.0])
    if len(num) > len(den):
        raise CampaignError(f"{name}: deg num {len(num) - 1} > deg den {len(den) - 1}: expected a proper "
                            f"{'controller' if name == 'G' else 'prefilter'}")
    return [float(v) for v in num], [float(v) for v in den], (None if ts is None else float(ts))


@dataclass(frozen=True)
class ControllerFile:
    """The controller of a file: continuous ``G``/``F`` (``control.TransferFunction``; F may be
    None) and, for a discrete file, its own coefficients ``discrete`` = {"G": (b, a), "F": ...}
    in z (highest power first) at ``ts_s``."""

    path: str
    G: Any
    F: Any
    ts_s: float | None
    discrete: dict[str, tuple[list[float], list[float]]] | None

    def controller_json(self, ts_s: float) -> dict:
        """The ``controller.json`` form at ``ts_s`` (the rig's sample period): the continuous G
        and F, and the discrete ones (the file's own coefficients, or Tustin of a continuous file)."""
        from workbench.design import DiscreteFilter, controller_dict

        if self.ts_s is None:
            out = controller_dict(self.G, self.F, ts_s, structure_params={"file": self.path})
            return out
        if abs(self.ts_s - ts_s) > 1e-12:
            raise PipelineError(f"{self.path}: ts_s = {self.ts_s:g} s, but the rig runs at {ts_s:g} s; give the "
                                "controller at the rig's sample period or in continuous time")
        out = controller_dict(self.G, self.F, ts_s, structure_params={"file": self.path})
        assert self.discrete is not None
        for part, (b, a) in self.discrete.items():
            b = [0.0] * (len(a) - len(b)) + list(b)       # z-polynomials -> q^-1 coefficients
            out[part]["discrete"] = DiscreteFilter(tuple(b), tuple(a), float(ts_s), "given").to_dict()
        out["discrete_source"] = "file (continuous part by inverse Tustin)"
        return out


def load_controller(ref: str) -> ControllerFile:
    """The controller of a TOML file (see the module docstring); a bad file or key is one
    :class:`PipelineError` naming it."""
    import control

    from workbench.design import SpecError
    from workbench.design.discrete import inverse_tustin

    path = Path(ref)
    controller_file_key(ref)
    try:
        d = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise PipelineError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise PipelineError(f"{path}: not a text file") from None
    for key in d:
        if key not in ("G", "F"):
            raise CampaignError(f"{path}: {key} is not allowed: expected the tables G and (optionally) F")
    if "G" not in d:
        raise CampaignError(f"{path}: G is missing: expected a table [G] with num/den or zeros/poles/gain")
    parts = {name: _polys(name, d[name]) for name in ("G", "F") if name in d}
    ts_set = {p[2] for p in parts.values()}
    if len(ts_set) != 1:
        raise CampaignError(f"{path}: G and F have different ts_s ({sorted(map(str, ts_set))}); give both the same")
    ts = ts_set.pop()
    tfs: dict[str, Any] = {}
    discrete: dict[str, tuple[list[float], list[float]]] | None = None
    if ts is None:
        for name, (num, den, _) in parts.items():
            tfs[name] = control.tf(num, den)
    else:
        discrete = {name: (num, den) for name, (num, den, _) in parts.items()}
        for name, (num, den, _) in parts.items():
            try:
                tfs[name] = control.tf(*inverse_tustin(num, den, ts))
            except SpecError:
                raise CampaignError(f"{path}: {name}: a discrete controller with a pole at z = -1 has no "
                                    "continuous (inverse Tustin) equivalent") from None
    return ControllerFile(str(path), tfs["G"], tfs.get("F"), ts, discrete)
