"""Do two ensembles give the same curves within their statistical errors?

The validation studies (time step, rate, damping, loading protocol: issue 6) each compare a run
against a reference run of the same realisations. On the common damage grid the difference of
each ensemble curve is divided by the combined standard error; the curves agree when that
stays of order one (about 95 % of the points within 2), and d_c agrees within its combined
bootstrap error.
"""

from __future__ import annotations

import numpy as np

from .stats import read_stats

__all__ = ["compare_stats"]

CURVES = ("m_max", "m_second", "m_av")


def compare_stats(path_a, path_b) -> dict:
    """Compare two statistics files; returns per curve the largest and typical |difference| / error."""
    a, b = read_stats(path_a), read_stats(path_b)
    da, db = a["curves"]["damage"], b["curves"]["damage"]
    n = min(len(da), len(db))
    if not np.allclose(da[:n], db[:n]):
        raise ValueError("the two statistics files use different damage grids (analyze both with the same --step)")
    out = {"points": n}
    for name in CURVES:
        ya, yb = a["curves"][name][:n], b["curves"][name][:n]
        err = np.hypot(a["curves"][name + "_err"][:n], b["curves"][name + "_err"][:n])
        ok = err > 0
        z = np.abs(ya - yb)[ok] / err[ok]
        out[name] = {"max_z": float(z.max()) if z.size else float("nan"),
                     "median_z": float(np.median(z)) if z.size else float("nan"),
                     "within_2": float(np.mean(z <= 2)) if z.size else float("nan")}
    ca, cb = a["critical"], b["critical"]
    sigma = float(np.hypot(ca["d_c_err"], cb["d_c_err"]))
    out["d_c"] = {"a": float(ca["d_c"]), "b": float(cb["d_c"]), "difference": float(cb["d_c"] - ca["d_c"]),
                  "z": float(abs(cb["d_c"] - ca["d_c"]) / sigma) if sigma > 0 else float("nan")}
    return out
