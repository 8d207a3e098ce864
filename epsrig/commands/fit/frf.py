"""`epsrig fit frf LOG...`: the plant frequency response and J_1m."""

from __future__ import annotations

from epsrig import app

from ._shared import add_common, show


def add(fsub) -> None:
    pq = fsub.add_parser("frf", help="plant frequency response (H1, coherence) and J_1m",
                         description="Frequency response of freq-response logs (H1 estimate and "
                         "coherence), compared with the 1-mass and 2-mass models, and a fit of J_1m.")
    add_common(pq)
    pq.add_argument("--coh-min", type=float, default=0.9, metavar="COH",
                    help="least coherence of the frequencies the J_1m fit uses (default 0.9)")
    pq.set_defaults(func=handler)


def handler(args) -> int:
    res = app.fit_frf(args.logs, app.load_params_file(args.params), coh_min=args.coh_min, out=args.out,
                      report=args.report)
    return show(res, args.json)
