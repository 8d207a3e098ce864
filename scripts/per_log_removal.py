"""The held-out RMS each candidate removes at diagnose's first step, log by log, beside the pooled
test: where an effect acts (a delay on the sweep, not on the preload run) and what a test per log
would see. Uses diagnose's own problem, folds (identification.diagnose.held_out_setup) and batch test.

    python scripts/per_log_removal.py PARAMS.toml LOG [LOG ...]

Prints, per candidate, the pooled batch test's p-value against the margin and, per log, its sliding
rows, the held-out RMS removed (mNm) and that log's own batch-test p-value against the margin.
"""

from __future__ import annotations

import sys

import numpy as np

from estimator.params import load_params
from identification import diagnose_stats as st
from identification.diagnose import held_out_setup
from identification.effect_data import prepare_log


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    P = load_params(argv[0])
    data = [prepare_log(p, P) for p in argv[1:]]
    h = held_out_setup(data, P)
    keep, lib, prob, base, cv = h.keep, h.lib, h.prob, h.base, h.cv
    e0, _, _ = cv(base)
    slide = prob.kind == 0
    for c in [c for c in lib if c not in keep]:
        e1, _, _ = cv(base + [c])
        parts = []
        for i in np.unique(prob.log_id[slide]):
            m = slide & (prob.log_id == i)
            a, b = e0[m], e1[m]
            ok = np.isfinite(a) & np.isfinite(b)
            removed = np.sqrt(np.mean(a[ok] ** 2)) - np.sqrt(np.mean(b[ok] ** 2))
            p = st.batch_test(a, b, np.zeros(int(m.sum()), int), st.MARGIN)["p_value"]
            parts.append(f"{data[i].name}: {int(ok.sum())} rows {1e3 * removed:+.3f} mNm p={p:.2g}")
        pooled = st.batch_test(e0[slide], e1[slide], prob.log_id[slide], st.MARGIN)["p_value"]
        print(f"{c:20s} pooled p={pooled:.2g} | " + " | ".join(parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
