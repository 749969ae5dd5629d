"""Several experiments: the covariance-weighted merge, the chi-square test, and the plant family.

Merge (``merge_models``): per-experiment estimates ``theta_i`` of (K, T1, T2) with covariances
``C_i`` give ``theta_bar = (sum C_i^-1)^-1 sum C_i^-1 theta_i`` and
``chi2 = sum (theta_i - theta_bar)^T C_i^-1 (theta_i - theta_bar)`` with ``(n - 1) p`` degrees
of freedom. A small p-value says the experiments differ by more than their estimation noise —
plant variation the QFT family must cover; otherwise the spread is estimation noise.

The family (``Family``) is the set of per-experiment models (each tagged with a label and the
environment stiffness) plus an interval box in (K, T1, T2): for each parameter the min over
experiments of ``estimate - z sd`` and the max of ``estimate + z sd``, ``z`` the two-sided normal
quantile of ``confidence``. ``models_table``/``frf_table`` build pandas DataFrames (pandas is
imported there only, for these two table builders).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import control
import numpy as np
from scipy import stats

from .errors import IdentDataError
from .frf import FrfResult
from .process import ProcessModel
from .structures import ModelStructure

_KT = ("k", "t1_s", "t2_s")
_NOMINALS = ("stiffest", "softest", "weighted", "box_center")


@dataclass(frozen=True)
class MergeResult:
    """Covariance-weighted mean of several estimates and the chi-square test of their agreement."""

    names: tuple[str, ...]
    mean: np.ndarray
    covariance: np.ndarray
    chi2: float
    dof: int
    p_value: float
    alpha: float
    verdict: str  # "plant_variation" or "estimation_noise"
    contributions: tuple[float, ...]

    @property
    def std(self) -> dict[str, float]:
        return {n: float(math.sqrt(max(v, 0.0))) for n, v in zip(self.names, np.diag(self.covariance), strict=True)}


def merge_models(models: Sequence[ProcessModel], *, alpha: float = 0.01,
                 names: tuple[str, ...] = _KT) -> MergeResult:
    """Covariance-weighted merge of ``names`` over ``models`` and the chi-square test (see module)."""
    if len(models) < 2:
        raise IdentDataError("merging needs at least two models", reason="too_short", field="models")
    thetas, infos = [], []
    for m in models:
        missing = [n for n in names if n not in m.param_names]
        if missing:
            raise IdentDataError(f"model {m.label or m.structure} has no parameter(s) {missing}",
                                 reason="bad_argument", field="names")
        idx = [m.param_names.index(n) for n in names]
        thetas.append(np.array([m.params[n] for n in names]))
        infos.append(np.linalg.pinv(m.covariance[np.ix_(idx, idx)], hermitian=True))
    info = sum(infos)
    cov = np.linalg.pinv(info, hermitian=True)
    mean = cov @ sum(W @ t for W, t in zip(infos, thetas, strict=True))
    contrib = [float((t - mean) @ W @ (t - mean)) for W, t in zip(infos, thetas, strict=True)]
    chi2 = float(sum(contrib))
    dof = (len(models) - 1) * len(names)
    p = float(stats.chi2.sf(chi2, dof))
    return MergeResult(names=tuple(names), mean=mean, covariance=cov, chi2=chi2, dof=dof, p_value=p, alpha=alpha,
                       verdict="plant_variation" if p < alpha else "estimation_noise",
                       contributions=tuple(contrib))


@dataclass(frozen=True)
class FamilyMember:
    """One experiment's model, its tag and (optionally) its nonparametric FRF."""

    label: str
    stiffness_n_per_m: float
    model: ProcessModel
    frf: FrfResult | None = None


@dataclass(frozen=True)
class Family:
    """The plant family for QFT design (see module docstring).

    ``nominal`` picks the nominal plant: ``'stiffest'`` (default, the experiment with the largest
    stiffness, as in the seed paper), ``'softest'``, ``'weighted'`` (covariance-weighted centre of
    all experiments) or ``'box_center'`` (centre of the envelope box). ``std_kind='robust'``
    inflates the box with the Newey–West ``std_robust`` of each model instead of the white-noise
    ``std`` (use it when the residual tests fail, e.g. on the nonlinear rig).
    """

    members: tuple[FamilyMember, ...]
    confidence: float = 0.95
    nominal: str = "stiffest"
    n_edge: int = 3
    std_kind: str = "std"
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.members:
            raise IdentDataError("a family needs at least one member", reason="too_short", field="members")
        if not 0.0 < self.confidence < 1.0:
            raise IdentDataError(f"confidence = {self.confidence!r} is not allowed: expected 0 < confidence < 1",
                                 reason="bad_argument", field="confidence")
        if self.nominal not in _NOMINALS:
            raise IdentDataError(f"nominal = {self.nominal!r} is not allowed: expected one of {_NOMINALS}",
                                 reason="bad_argument", field="nominal")
        if self.std_kind not in ("std", "robust"):
            raise IdentDataError(f"std_kind = {self.std_kind!r} is not allowed: expected 'std' or 'robust'",
                                 reason="bad_argument", field="std_kind")
        if not isinstance(self.n_edge, int) or self.n_edge < 2:
            raise IdentDataError(f"n_edge = {self.n_edge!r} is not allowed: expected an integer >= 2",
                                 reason="bad_argument", field="n_edge")
        for m in self.members:
            s = ModelStructure.parse(m.model.structure)
            if s.name != "P2":
                raise IdentDataError(f"member {m.label!r} has structure {m.model.structure}; the family needs"
                                     f" P2 models (K, T1, T2 only: a delay or zero would be dropped silently)",
                                     reason="bad_argument", field="members")
        object.__setattr__(self, "members", tuple(self.members))

    @classmethod
    def from_models(cls, models: Sequence[ProcessModel], *, labels: Sequence[str] | None = None,
                    stiffness_n_per_m: Sequence[float] | None = None, frfs: Sequence[FrfResult | None] | None = None,
                    confidence: float = 0.95, nominal: str = "stiffest", n_edge: int = 3,
                    std_kind: str = "std") -> Family:
        """Build from per-experiment models (labels default to ``model.label`` or ``e{i}``)."""
        n = len(models)
        labels = list(labels) if labels is not None else [m.label or f"e{i}" for i, m in enumerate(models)]
        stiff = list(stiffness_n_per_m) if stiffness_n_per_m is not None else [float("nan")] * n
        frfs = list(frfs) if frfs is not None else [None] * n
        if not len(labels) == len(stiff) == len(frfs) == n:
            raise IdentDataError("labels, stiffness_n_per_m and frfs must match the models in length",
                                 reason="shape", field="labels")
        return cls(members=tuple(FamilyMember(label=lab, stiffness_n_per_m=float(k), model=m, frf=f)
                                 for lab, k, m, f in zip(labels, stiff, models, frfs, strict=True)),
                   confidence=confidence, nominal=nominal, n_edge=n_edge, std_kind=std_kind)

    # --- envelope -----------------------------------------------------------------------------
    @property
    def z(self) -> float:
        return float(stats.norm.ppf(0.5 + self.confidence / 2.0))

    @property
    def models(self) -> tuple[ProcessModel, ...]:
        return tuple(m.model for m in self.members)

    def envelope(self) -> dict[str, tuple[float, float]]:
        """Interval box ``{name: (lo, hi)}`` for k, t1_s, t2_s (estimate -/+ z sd, min/max)."""
        z = self.z

        def sd(m: FamilyMember, n: str) -> float:
            return m.model.std_robust.get(n, m.model.std[n]) if self.std_kind == "robust" else m.model.std[n]

        out = {}
        for n in _KT:
            lo = min(m.model.params[n] - z * sd(m, n) for m in self.members)
            hi = max(m.model.params[n] + z * sd(m, n) for m in self.members)
            out[n] = (float(max(lo, 1e-12 if n != "k" else lo)), float(hi))
        return out

    def aggregate(self) -> list[dict[str, float | str]]:
        """Per member the (K, T1+T2, T1 T2) description with 1-sd values."""
        rows: list[dict[str, float | str]] = []
        for m in self.members:
            d = m.model.derived
            rows.append({"label": m.label, "k": m.model.k, "k_std": m.model.std["k"],
                         "t_sum_s": d["t_sum_s"], "t_sum_s_std": d["t_sum_s_std"],
                         "t_prod_s2": d["t_prod_s2"], "t_prod_s2_std": d["t_prod_s2_std"]})
        return rows

    def merge(self, alpha: float = 0.01) -> MergeResult:
        """Covariance-weighted merge and chi-square test over the members."""
        return merge_models(self.models, alpha=alpha)

    def nominal_params(self) -> tuple[float, float, float]:
        """(k, t1_s, t2_s) of the nominal plant chosen by ``nominal``."""
        if self.nominal in ("stiffest", "softest"):
            stiff = [m.stiffness_n_per_m for m in self.members]
            if all(math.isnan(s) for s in stiff):
                idx = 0
            else:
                vals = [(-math.inf if math.isnan(s) else s) for s in stiff] if self.nominal == "stiffest" else \
                    [(math.inf if math.isnan(s) else s) for s in stiff]
                idx = int(np.argmax(vals) if self.nominal == "stiffest" else np.argmin(vals))
            m = self.members[idx].model
            return (m.k, m.t1_s, m.t2_s)
        if self.nominal == "weighted":
            if len(self.members) == 1:
                m = self.members[0].model
                return (m.k, m.t1_s, m.t2_s)
            mean = self.merge().mean
            return (float(mean[0]), float(mean[1]), float(mean[2]))
        env = self.envelope()
        k, t1, t2 = (0.5 * (env[n][0] + env[n][1]) for n in _KT)
        return (k, t1, t2)

    def nominal_tf(self) -> control.TransferFunction:
        return p2_tf(*self.nominal_params())

    def samples(self) -> list[dict[str, float | str]]:
        """The plant set design needs: box corners, points along the box edges (``n_edge`` per edge,
        corners included once), and each experiment's model. Each item has ``k``, ``t1_s``,
        ``t2_s`` and ``kind`` (``corner``/``edge``/``experiment``) and ``label``."""
        env = self.envelope()
        axes = [env[n] for n in _KT]
        pts: dict[tuple[float, float, float], dict[str, float | str]] = {}
        for c in itertools.product(*[(lo, hi) for lo, hi in axes]):
            pts[(c[0], c[1], c[2])] = {"k": c[0], "t1_s": c[1], "t2_s": c[2], "kind": "corner", "label": "corner"}
        for axis in range(3):
            others = [i for i in range(3) if i != axis]
            lo, hi = axes[axis]
            for fixed in itertools.product(*[axes[i] for i in others]):
                for v in np.linspace(lo, hi, self.n_edge)[1:-1]:
                    p = [0.0, 0.0, 0.0]
                    p[axis] = float(v)
                    p[others[0]], p[others[1]] = fixed
                    key = (p[0], p[1], p[2])
                    pts.setdefault(key, {"k": p[0], "t1_s": p[1], "t2_s": p[2], "kind": "edge", "label": "edge"})
        out = list(pts.values())
        for m in self.members:
            out.append({"k": m.model.k, "t1_s": m.model.t1_s, "t2_s": m.model.t2_s, "kind": "experiment",
                        "label": m.label})
        return out

    def sample_tfs(self) -> list[control.TransferFunction]:
        return [p2_tf(float(p["k"]), float(p["t1_s"]), float(p["t2_s"])) for p in self.samples()]

    # --- serialisation ------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-safe dict for ``family.json``: members (models, FRFs), envelope, nominal, samples."""
        k, t1, t2 = self.nominal_params()
        merge = None
        if len(self.members) >= 2:
            mr = self.merge()
            merge = {"names": list(mr.names), "mean": [float(v) for v in mr.mean],
                     "covariance": mr.covariance.tolist(), "chi2": mr.chi2, "dof": mr.dof,
                     "p_value": mr.p_value, "verdict": mr.verdict}
        return {
            "schema": "workbench.ident.family/1",
            "confidence": self.confidence, "z": self.z, "nominal": self.nominal, "n_edge": self.n_edge,
            "std_kind": self.std_kind,
            "envelope": {n: list(v) for n, v in self.envelope().items()},
            "nominal_params": {"k": k, "t1_s": t1, "t2_s": t2},
            "aggregate": self.aggregate(),
            "merge": merge,
            "samples": self.samples(),
            "members": [{"label": m.label, "stiffness_n_per_m": None if math.isnan(m.stiffness_n_per_m)
                         else m.stiffness_n_per_m, "model": m.model.to_dict(),
                         "frf": None if m.frf is None else m.frf.to_dict()} for m in self.members],
            "meta": dict(self.meta),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Family:
        members = tuple(FamilyMember(label=m["label"], stiffness_n_per_m=float("nan") if m["stiffness_n_per_m"]
                                     is None else float(m["stiffness_n_per_m"]),
                                     model=ProcessModel.from_dict(m["model"]),
                                     frf=None if m.get("frf") is None else FrfResult.from_dict(m["frf"]))
                        for m in d["members"])
        return cls(members=members, confidence=float(d["confidence"]), nominal=d["nominal"],
                   n_edge=int(d["n_edge"]), std_kind=d.get("std_kind", "std"), meta=dict(d.get("meta", {})))

    # --- tables (pandas imported here only) ----------------------------------------------------
    def models_table(self):
        """One row per experiment: label, stiffness, structure, k, t1_s, t2_s (+ _std), T1+T2, T1 T2,
        fit %, initial, noise, residual tests, information criteria, warnings count."""
        import pandas as pd

        rows = []
        for m in self.members:
            md = m.model
            rows.append({
                "label": m.label, "stiffness_n_per_m": m.stiffness_n_per_m, "structure": md.structure,
                "k": md.k, "k_std": md.std["k"], "t1_s": md.t1_s, "t1_s_std": md.std["t1_s"],
                "t2_s": md.t2_s, "t2_s_std": md.std["t2_s"],
                "k_std_robust": md.std_robust.get("k", float("nan")),
                "t1_s_std_robust": md.std_robust.get("t1_s", float("nan")),
                "t2_s_std_robust": md.std_robust.get("t2_s", float("nan")), "td_s": md.td_s, "tz_s": md.tz_s,
                "t_sum_s": md.derived["t_sum_s"], "t_prod_s2": md.derived["t_prod_s2"],
                "fit_percent": md.fit_percent, "initial": md.initial, "noise_std": md.noise_std,
                "resid_auto_passed": md.residual.auto_passed, "resid_auto_n_outside": md.residual.auto_n_outside,
                "resid_xcorr_passed": md.residual.xcorr_passed,
                "resid_xcorr_n_outside": md.residual.xcorr_n_outside,
                "aic": md.aic, "bic": md.bic, "fpe": md.fpe, "n_samples": md.n_samples, "ts_s": md.ts_s,
                "n_warnings": len(md.warnings), "warnings": "; ".join(md.warnings),
            })
        return pd.DataFrame(rows)

    def frf_table(self):
        """Long table: label, stiffness, omega_rad_s, re, im, mag_db, phase_deg, variance, coherence,
        snr_db, model_re, model_im (the member's model, exact ZOH, on the same lines)."""
        import pandas as pd

        frames = []
        for m in self.members:
            if m.frf is None:
                continue
            f = m.frf
            gm = m.model.frequency_response(f.omega_rad_s, discrete=True)
            frames.append(pd.DataFrame({
                "label": m.label, "stiffness_n_per_m": m.stiffness_n_per_m, "omega_rad_s": f.omega_rad_s,
                "re": f.g.real, "im": f.g.imag, "mag_db": 20 * np.log10(np.abs(f.g)),
                "phase_deg": np.degrees(np.unwrap(np.angle(f.g))), "variance": f.variance,
                "coherence": f.coherence, "snr_db": f.snr_db, "model_re": gm.real, "model_im": gm.imag}))
        if not frames:
            return pd.DataFrame(columns=["label", "stiffness_n_per_m", "omega_rad_s", "re", "im", "mag_db",
                                         "phase_deg", "variance", "coherence", "snr_db", "model_re", "model_im"])
        return pd.concat(frames, ignore_index=True)


def p2_tf(k: float, t1_s: float, t2_s: float) -> control.TransferFunction:
    """``K / ((1 + T1 s)(1 + T2 s))`` as a ``control.TransferFunction``."""
    return control.tf([k], [t1_s * t2_s, t1_s + t2_s, 1.0])
