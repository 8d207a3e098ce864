"""What the held-out data support: every subset of up to three candidates, scored and weighted.

The forward selection of `diagnose` names effects one test at a time. Beside it, every subset S of
up to MAX_SIZE candidates (at most MAX_MODELS models; with more candidates, those of the first
step that remove most held-out error) is scored on the same folds by its held-out RMS on the
sliding rows. Each member's searched parameters keep, fold by fold, the values its own search
found when it was tried alone (`Problem.fit(..., refine=False)` of baseline + member on that
fold's training set): a subset solves only its linear part again, so 129 models cost a few
hundred linear solves from the per-atom cross-products (`identification.gram`).

Weights. Occam's window (Madigan & Raftery 1994) with the diagnosis's practical margin: a subset
is kept only when every member removes at least MARGIN of held-out RMS given the other members
(RMS(S without e) - RMS(S) >= margin): a model with a member that does not pay for itself is
represented by its smaller model. Over the models kept (the baseline always is), the weights are
the pseudo-Bayesian model-averaging weights of the held-out Gaussian log score (Geisser & Eddy
1979; Yao et al. 2018), with the n / tau effective rows of the dependent residual:

    log w_S = -(n / (2 tau)) log SSE_S + const,      sum of w_S = 1.

An effect's inclusion weight is the sum of the weights of the kept subsets that contain it. Weight
shared between two effects (each well below 1, their sum near it) is what "ambiguous" means on
these data; an inclusion near 1 for an effect the test did not name says the data support it but
the test found too few independent samples to reject its margin at the family-wise level.
These weights are reported; naming stays with the test and its gates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from .effect_fit import Problem

MAX_SIZE = 3
MAX_MODELS = 130


@dataclass(frozen=True)
class Subset:
    effects: tuple[str, ...]
    rmse: float            # held-out RMS on the sliding rows (Nm)
    kept: bool             # in Occam's window: every member removes at least the margin
    weight: float          # pseudo-BMA weight over the kept subsets (0 outside the window)


@dataclass(frozen=True)
class Support:
    """The subsets scored (`models`, best first), each candidate's inclusion weight, the margin and
    the effective rows n / tau of the weights."""

    models: tuple[Subset, ...]
    inclusion: dict[str, float]
    margin: float
    n_effective: float

    def to_json(self) -> dict:
        return {"models": len(self.models), "margin": self.margin, "n_effective": self.n_effective,
                "inclusion": self.inclusion,
                "top": [{"effects": list(s.effects), "rmse_heldout": s.rmse, "weight": s.weight}
                        for s in self.models if s.kept][:5]}

    def line(self) -> str:
        inc = sorted(((v, k) for k, v in self.inclusion.items() if v >= 0.005), reverse=True)
        best = max(self.models, key=lambda s: s.weight)
        what = " + ".join(best.effects) or "the baseline alone"
        return (f"held-out support over {len(self.models)} subsets (each member removing >= "
                f"{1e3 * self.margin:.2f} mNm): "
                + (", ".join(f"{k} {v:.2f}" for v, k in inc) if inc else "no candidate")
                + f"; most supported: {what} (weight {best.weight:.2f}, RMS {1e3 * best.rmse:.2f} mNm)")


def candidate_pool(rows: list[dict], max_size: int = MAX_SIZE, max_models: int = MAX_MODELS) -> list[str]:
    """The candidates the subsets are built from: all, or the most error-removing first-step rows
    so that the subsets of up to `max_size` are at most `max_models`."""
    names = [r["name"] for r in sorted(rows, key=lambda r: -r["error_reduction"])]
    while names and sum(math.comb(len(names), s) for s in range(1, max_size + 1)) > max_models:
        names.pop()
    return names


def _searched(prob: Problem, c: str, fr) -> dict[str, float]:
    got = fr.effect_params.get(c, {})
    return {p.name: got[p.name] for p in prob.lib[c].nonlinear_params if p.name in got}


def support(prob: Problem, train: list[np.ndarray], tests: list[np.ndarray],
            base: list[str], cands: list[str], tau: float, margin: float,
            max_size: int = MAX_SIZE) -> Support:
    """Held-out RMS of baseline + every subset of `cands` up to `max_size` (module docstring) on the
    test sets `tests` (sliding rows of each fold), the window and the weights."""
    k = len(train)
    # only the searched values: the linear ones are solved again, and columns are cached by these
    own = {c: [_searched(prob, c, prob.fit(base + [c], rows=train[j], refine=False)) for j in range(k)]
           for c in cands}
    n = int(sum(int(t.sum()) for t in tests))

    def rmse(sub: tuple[str, ...]) -> float:
        sse = 0.0
        for j in range(k):
            nl = {e: dict(own[e][j]) for e in sub}
            sse += prob.heldout_sse(base + list(sub), nl, train[j], tests[j])
        return math.sqrt(sse / max(n, 1))

    subs = [()] + [s for size in range(1, max_size + 1) for s in combinations(cands, size)]
    R = {s: rmse(s) for s in subs}
    kept = {s: all(R[tuple(e for e in s if e != m)] - R[s] >= margin for m in s) for s in subs}
    n_eff = n / max(tau, 1.0)
    logw = {s: -n_eff * math.log(max(R[s], 1e-300)) for s in subs if kept[s]}  # (n/2) log SSE = n log RMS
    top = max(logw.values())
    z = sum(math.exp(v - top) for v in logw.values())
    w = {s: math.exp(logw[s] - top) / z if s in logw else 0.0 for s in subs}
    models = tuple(sorted((Subset(s, R[s], kept[s], w[s]) for s in subs), key=lambda m: (-m.weight, m.rmse)))
    inclusion = {c: float(sum(w[s] for s in subs if c in s)) for c in cands}
    return Support(models, inclusion, margin, float(n_eff))
