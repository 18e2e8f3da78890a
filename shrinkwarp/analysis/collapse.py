"""``shrinkwarp collapse``: finite-size scaling of several statistics files (one per R).

Fits the order parameter <M_max>/M0 = R^(-beta/nu) Phi((d - d_c) R^(1/nu)) and the
susceptibility <M_av> = R^(gamma/nu) Psi(...) (M_av in mean cell masses), each alone and jointly
(shared d_c and 1/nu), with the paper's 1% errors and a bootstrap over realisations; and
d_c(R) = d_c(inf) + A R^(-1/nu) from the peak positions (MODEL.md section 6, paper Figs. 7-9).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass

import numpy as np

from . import scaling
from .stats import read_stats

__all__ = ["ScalingData", "load_scaling_data", "collapse_analysis", "format_table", "PERCOLATION_2D"]

# exact 2D percolation exponents
PERCOLATION_2D = {"inv_nu": 3 / 4, "beta_nu": 5 / 48, "gamma_nu": 43 / 24, "nu": 4 / 3, "beta": 5 / 36, "gamma": 43 / 18}


@dataclass
class ScalingData:
    """The curves of several sizes, with each realisation's curves for the bootstrap."""

    sizes: np.ndarray
    damage: list
    m_max: list
    m_av: list
    per_m_max: list
    per_m_av: list
    d_c: np.ndarray
    d_c_err: np.ndarray
    attrs: list


def load_scaling_data(paths) -> ScalingData:
    """Read statistics files and sort them by radius (each must have a different R)."""
    stats = [read_stats(p) for p in paths]
    if len(stats) < 2:
        raise ValueError("a collapse needs statistics files of at least two radii")
    sizes = np.array([float(s["attrs"]["radius"]) for s in stats])
    if len(np.unique(sizes)) != len(sizes):
        raise ValueError(f"the statistics files must have different radii, got {sorted(sizes)}")
    order = np.argsort(sizes)
    stats = [stats[k] for k in order]
    return ScalingData(
        sizes=sizes[order],
        damage=[s["curves"]["damage"] for s in stats],
        m_max=[s["curves"]["m_max"] for s in stats],
        m_av=[s["curves"]["m_av"] for s in stats],
        per_m_max=[s["per_realisation"]["m_max"] for s in stats],
        per_m_av=[s["per_realisation"]["m_av"] for s in stats],
        d_c=np.array([s["critical"]["d_c"] for s in stats]),
        d_c_err=np.array([s["critical"]["d_c_err"] for s in stats]),
        attrs=[s["attrs"] for s in stats],
    )


def _curves(data: ScalingData, ys, window):
    return scaling.make_curves(data.sizes, data.damage, ys, window=window)


def _derived_errors(fit) -> dict:
    """nu, beta, gamma with (minus, plus) errors from the 1%-rule bounds of 1/nu and the exponents.

    nu = 1/(1/nu) takes the ends of the 1/nu interval: its plus error is inf where the interval
    reaches 1/nu <= 0 (or its minus error of 1/nu is inf). beta = (beta/nu) nu and gamma =
    (gamma/nu) nu add the two contributions in quadrature, absolute rather than relative (beta/nu
    may be 0); an infinite contribution makes the error inf.
    """
    e = fit.errors
    out = {}
    inv, nu = fit.inv_nu, fit.nu
    m, p = e.get("inv_nu", (np.nan, np.nan))
    nu_minus = nu - 1 / (inv + p)
    nu_plus = np.nan if np.isnan(m) else (1 / (inv - m) - nu if inv - m > 0 else np.inf)
    out["nu"] = (nu, (float(nu_minus), float(nu_plus)))

    def times(a, b):  # a b, with 0 * inf = 0 (no contribution from a zero factor)
        return 0.0 if a == 0 else a * b

    for name, exp_name in (("beta", "beta_nu"), ("gamma", "gamma_nu")):
        value = getattr(fit, name)
        if value is None:
            continue
        x = fit.params[exp_name]
        em, ep = e.get(exp_name, (np.nan, np.nan))
        out[name] = (value, (float(np.hypot(times(nu, em), times(abs(x), nu_minus))),
                             float(np.hypot(times(nu, ep), times(abs(x), nu_plus)))))
    return out


def collapse_analysis(data: ScalingData, *, half_window=0.1, n_boot=30, seed=0, grid=9, log=True,
                      profile_points=0) -> dict:
    """Single and joint collapses with both kinds of error, and the d_c(R) fit.

    The damage window is ``d_c(R) +- half_window`` around the peaks of the sizes; search boxes
    are wide around the expected values (d_c within the window, 0.2 <= 1/nu <= 2,
    0 <= beta/nu <= 0.6, 0.5 <= gamma/nu <= 3). A size without a d_c (its <M_av> peaks at an end
    of its damage grid: NaN) takes part in the collapses but not in placing the window or in the
    d_c(R) fits, which use the sizes with a d_c and an error > 0.

    With ``profile_points`` >= 2 the joint fit's ``P_b`` is also profiled along d_c: that many
    values evenly over the d_c search box and the joint fit's d_c, 1/nu and both exponents refitted over their boxes at
    each (``scaling.profile``; about as costly as ``profile_points`` joint fits), in the result as
    ``"profile"`` (None without). Where d_c(R) hardly shifts with R, d_c and 1/nu trade off along
    a valley of ``P_b``, and the profile shows how far the fit can slide along it.
    """
    if int(profile_points) != profile_points or profile_points < 0 or profile_points == 1:
        raise ValueError(f"profile_points must be 0 or an integer >= 2, got {profile_points}")
    if not np.any(np.isfinite(data.d_c)):
        raise ValueError("no size has a d_c (every <M_av> peaks at an end of its damage grid): "
                         "the damage window cannot be placed")
    window = (float(np.nanmin(data.d_c) - half_window), float(np.nanmax(data.d_c) + half_window))
    box = {"d_c": (window[0] + 0.3 * half_window, window[1] - 0.3 * half_window), "inv_nu": (0.2, 2.0)}
    order = _curves(data, data.m_max, window)
    sus = _curves(data, data.m_av, window)
    common = dict(grid=(grid, grid, grid), log=log)
    exponents = {"beta_nu": (0.0, 0.6), "gamma_nu": (0.5, 3.0)}  # the boxes of every fit (and the profile)
    fits = {
        "order": scaling.fit_collapse(order, kind="order", exponent=exponents["beta_nu"], **box, **common),
        "susceptibility": scaling.fit_collapse(sus, kind="susceptibility", exponent=exponents["gamma_nu"], **box,
                                               **common),
        "joint": scaling.fit_joint(order, sus, **exponents, grid=(grid,) * 4, log=log, **box),
    }
    rng = np.random.default_rng(seed)

    def resample(which):
        def draw(r):
            picks = [r.integers(0, len(p), len(p)) for p in data.per_m_max]
            mm = [p[k].mean(axis=0) for p, k in zip(data.per_m_max, picks)]
            ma = [p[k].mean(axis=0) for p, k in zip(data.per_m_av, picks)]
            if which == "order":
                return _curves(data, mm, window)
            if which == "susceptibility":
                return _curves(data, ma, window)
            return _curves(data, mm, window), _curves(data, ma, window)

        return draw

    boot = {}
    if n_boot >= 2:
        for name, fit in fits.items():
            # a box around the full-data fit keeps the refits fast and on the same minimum
            near = {"d_c": (fit.d_c - 0.05, fit.d_c + 0.05), "inv_nu": (max(0.05, fit.inv_nu * 0.5), fit.inv_nu * 1.6)}
            if name == "joint":
                kw = dict(beta_nu=(0.0, max(0.1, 2 * fit.exponent)), gamma_nu=(0.5 * fit.exponent2, 1.6 * fit.exponent2),
                          grid=(5, 5, 5, 5), log=log, **near)
            else:
                kw = dict(kind=name, exponent=(0.0, max(0.1, 2 * fit.exponent)) if name == "order"
                          else (0.5 * fit.exponent, 1.6 * fit.exponent), grid=(5, 5, 5), log=log, **near)
            boot[name] = scaling.bootstrap_collapse(resample(name), n_boot, rng=rng, **kw)
    prof = None
    if profile_points:
        joint = functools.partial(scaling.fit_joint, order, sus, inv_nu=box["inv_nu"], **exponents,
                                  grid=(1, grid, grid, grid), log=log, errors=False)
        # the joint fit's own d_c among the values, so that the profile's lowest is the fit's minimum
        values = np.union1d(np.linspace(*box["d_c"], int(profile_points)), [fits["joint"].d_c])
        prof = scaling.profile(joint, "d_c", values)
    ok = _with_d_c(data)
    shift = scaling.fit_dc_shift(data.sizes[ok], data.d_c[ok], d_c_err=data.d_c_err[ok]) if ok.sum() >= 3 else None
    return {"window": window, "fits": fits, "bootstrap": boot, "dc_shift": shift, "sizes": data.sizes,
            "d_c_of_R": data.d_c, "d_c_err_of_R": data.d_c_err,
            "dc_shift_fixed": _shift_with_fixed_limit(data, fits["joint"].d_c), "profile": prof}


def _with_d_c(data) -> np.ndarray:
    """The sizes whose d_c and its error can enter a d_c(R) fit."""
    return np.isfinite(data.d_c) & np.isfinite(data.d_c_err) & (data.d_c_err > 0)


def _shift_with_fixed_limit(data, d_c_inf):
    """The paper's Fig. 9: d_c(R) - d_c(inf) = A R^(-1/nu) with d_c(inf) taken from the collapse.

    Returns (A, A_err, inv_nu, inv_nu_err), NaN where the fit cannot be made (fewer than three
    sizes with a d_c and an error, or a fit that does not converge, e.g. when d_c(R) - d_c(inf)
    changes sign, or a 1/nu at a bound of ``scaling.INV_NU_RANGE``). The errors take d_c(inf) as
    exact.
    """
    import warnings

    from scipy.optimize import OptimizeWarning, curve_fit

    nan = (np.nan,) * 4
    ok = _with_d_c(data)
    if ok.sum() < 3:
        return nan
    sizes, diff, sigma = data.sizes[ok], data.d_c[ok] - d_c_inf, data.d_c_err[ok]
    guess = (diff[0] * sizes[0] ** 0.75, 0.75)
    lo, hi = scaling.INV_NU_RANGE
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)  # reported as NaN errors instead
            (a, x), cov = curve_fit(lambda r, a, x: a * r ** (-x), sizes, diff, p0=guess, sigma=sigma,
                                    absolute_sigma=True, bounds=([-np.inf, lo], [np.inf, hi]), maxfev=20000)
    except (RuntimeError, ValueError):
        return nan
    if not lo * 1.001 < x < hi / 1.001:  # 1/nu at a bound: no power law in these shifts (as fit_dc_shift)
        return nan
    err = np.sqrt(np.diag(cov)) if np.all(np.isfinite(cov)) else (np.nan, np.nan)
    return float(a), float(err[0]), float(x), float(err[1])


def _fmt(value, err=None, boot=None):
    text = f"{value:8.4f}"
    if err is not None:
        text += f" (-{err[0]:.4f} +{err[1]:.4f})"
    if boot is not None:
        text += f" [68%: {boot.low:.4f} .. {boot.high:.4f}]"
    return text


PROFILE_RISES = (0.01, 0.05)  # the intervals of the profile reported: P_b within 1 % and 5 % of its minimum


def _profile_summary(prof) -> dict:
    """The profile's intervals, each with the range of 1/nu over the values scanned inside it and
    whether a refit there stopped at the edge of a search box (then the interval may be too narrow)."""
    out = {}
    inv_nu = np.array([f.inv_nu for f in prof.fits])
    for rise in PROFILE_RISES:
        low, high, open_low, open_high = prof.interval(rise)
        inside = (prof.values >= low) & (prof.values <= high)  # holds the lowest value at least
        out[rise] = {"d_c": (low, high), "open": (open_low, open_high),
                     "inv_nu": (float(inv_nu[inside].min()), float(inv_nu[inside].max())),
                     "edge_inside": any(f.on_edge for f, k in zip(prof.fits, inside) if k)}
    return out


def _relative(quality):
    """P_b over its lowest (as it is where the lowest is 0: exact data)."""
    low = float(np.min(quality))
    return quality / low if low > 0 else quality


def _profile_lines(prof) -> list:
    k = int(np.argmin(prof.quality))
    lines = [f"\njoint P_b along d_c (1/nu, beta/nu, gamma/nu refitted at each of {len(prof.values)} values, "
             f"{prof.values[0]:.4f} .. {prof.values[-1]:.4f}; lowest {prof.quality[k]:.4g} at {prof.values[k]:.4f})"]
    for rise, v in _profile_summary(prof).items():
        (low, high), (ol, oh), (n0, n1) = v["d_c"], v["open"], v["inv_nu"]
        ends = f"{'<=' if ol else ''}{low:.4f} .. {'>=' if oh else ''}{high:.4f}"
        edge = "; a refit there stopped at a box edge (*): the range may be too narrow" if v["edge_inside"] else ""
        lines.append(f"  within {rise:.0%} of it for d_c {ends}, 1/nu {n0:.3f} .. {n1:.3f} over the values there{edge}")
    lines.append("  d_c       P_b/min   1/nu   beta/nu gamma/nu   (* a refit at the edge of its search box)")
    for v, r, f in zip(prof.values, _relative(prof.quality), prof.fits):
        mark = f"  * {', '.join(f.on_edge)}" if f.on_edge else ""
        lines.append(f"  {v:.4f}   {r:7.4f}  {f.inv_nu:6.3f}  {f.exponent:6.3f}  {f.exponent2:6.3f}{mark}")
    return lines


def format_table(result: dict, *, reference: dict | None = None) -> str:
    """A text table: each fit's parameters with 1%-rule errors (-/+) and bootstrap 68% intervals."""
    lines = [f"damage window {result['window'][0]:.3f} .. {result['window'][1]:.3f}; sizes {[float(r) for r in result['sizes']]}"]
    lines.append("d_c(R): " + ", ".join(f"R={r:g}: {d:.4f}+-{e:.4f}" for r, d, e in
                                          zip(result["sizes"], result["d_c_of_R"], result["d_c_err_of_R"])))
    for name, fit in result["fits"].items():
        boot = result["bootstrap"].get(name, {})
        lines.append(f"\n{name} collapse (P_b = {fit.quality:.4g})")
        rows = dict(fit.params)
        for key, value in rows.items():
            ref = f"   exact 2D percolation {reference[key]:.4f}" if reference and key in reference else ""
            lines.append(f"  {key:9s} {_fmt(value, fit.errors.get(key), boot.get(key))}{ref}")
        for key, (value, err) in _derived_errors(fit).items():
            ref = f"   exact 2D percolation {reference[key]:.4f}" if reference and key in reference else ""
            lines.append(f"  {key:9s} {_fmt(value, err, boot.get(key))}{ref}")
        if fit.on_edge:
            lines.append(f"  warning: on the edge of the search box: {', '.join(fit.on_edge)}")
    if result.get("profile") is not None:
        lines += _profile_lines(result["profile"])
    a, a_err, x, x_err = result["dc_shift_fixed"]
    lines.append(f"\nd_c(R) - d_c(inf) = A R^(-1/nu) with d_c(inf) = {result['fits']['joint'].d_c:.4f} of the joint "
                 f"collapse (the paper's Fig. 9): A = {a:.4g} +- {a_err:.3g}, 1/nu = {x:.4f} +- {x_err:.4f}")
    s = result["dc_shift"]
    if s is None:
        lines.append("d_c(R) = d_c(inf) + A R^(-1/nu), all free: needs at least three radii")
    else:
        lines.append(f"d_c(R) = d_c(inf) + A R^(-1/nu), all free: d_c(inf) = {s.d_c_inf:.4f} +- {s.d_c_inf_err:.4f}, "
                     f"A = {s.A:.4g} +- {s.A_err:.3g}, 1/nu = {s.inv_nu:.4f} +- {s.inv_nu_err:.4f}, "
                     f"chi2 = {s.chi2:.3g} for {s.dof} degrees of freedom")
        if s.degenerate:
            lines.append("  warning: degenerate: 1/nu at a bound of its range (or the fit failed): d_c(R) shows no "
                         "shift this fit can resolve, and d_c(inf) is a weighted mean of some sizes, not a limit")
    return "\n".join(lines)


def _profile_json(prof) -> dict:
    return {"parameter": prof.name, "values": prof.values.tolist(), "quality": prof.quality.tolist(),
            "inv_nu": [f.inv_nu for f in prof.fits], "beta_nu": [f.exponent for f in prof.fits],
            "gamma_nu": [f.exponent2 for f in prof.fits], "on_edge": [list(f.on_edge) for f in prof.fits],
            "intervals": {f"{rise:g}": {"d_c": list(v["d_c"]), "open": list(v["open"]), "inv_nu": list(v["inv_nu"]),
                                        "edge_inside": v["edge_inside"]}
                          for rise, v in _profile_summary(prof).items()}}


def result_to_json(result: dict) -> str:
    def fit_dict(fit):
        return {"params": fit.params, "errors_1pct": {k: list(v) for k, v in fit.errors.items()},
                "quality": fit.quality, "on_edge": list(fit.on_edge),
                "derived": {k: {"value": v, "errors_1pct": list(e)} for k, (v, e) in _derived_errors(fit).items()}}

    out = {
        "window": result["window"],
        "sizes": list(map(float, result["sizes"])),
        "d_c_of_R": list(map(float, result["d_c_of_R"])),
        "d_c_err_of_R": list(map(float, result["d_c_err_of_R"])),
        "fits": {k: fit_dict(v) for k, v in result["fits"].items()},
        "bootstrap": {k: {p: {"low": b.low, "median": b.median, "high": b.high, "std": b.std}
                          for p, b in v.items()} for k, v in result["bootstrap"].items()},
        "dc_shift": None if result["dc_shift"] is None else
        {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v))
         for k, v in vars(result["dc_shift"]).items() if np.isscalar(v)},
        "dc_shift_fixed_limit": dict(zip(("A", "A_err", "inv_nu", "inv_nu_err"), result["dc_shift_fixed"])),
        "percolation_2d": PERCOLATION_2D,
        "profile": None if result.get("profile") is None else _profile_json(result["profile"]),
    }
    return json.dumps(out, indent=1, default=float)


def _plot_profile(ax, prof, d_c):
    """The joint P_b along d_c (relative to its lowest) and the 1/nu refitted there; nothing without a profile."""
    if prof is None:
        ax.set_axis_off()
        return
    rel = _relative(prof.quality)
    ax.plot(prof.values, rel, "o-", ms=3, color="k", label="P_b / lowest")
    for rise in PROFILE_RISES:
        ax.axhline(1 + rise, color="0.6", lw=0.8, ls="--")
    ax.axvline(d_c, color="C3", lw=0.8, label=f"joint d_c = {d_c:.4f}")
    ax.set_xlabel("d_c (fixed; 1/nu and the exponents refitted)")
    ax.set_ylabel("joint P_b / its lowest")
    finite = rel[np.isfinite(rel)]
    if finite.size and finite.min() > 0:
        ax.set_ylim(0.99, min(1.3, float(finite.max()) * 1.01))
    twin = ax.twinx()
    twin.plot(prof.values, [f.inv_nu for f in prof.fits], "s:", ms=3, color="C0", label="1/nu (right)")
    twin.set_ylabel("1/nu", color="C0")
    low, high, open_low, open_high = prof.interval(PROFILE_RISES[0])
    ax.set_title(f"P_b along d_c: within {PROFILE_RISES[0]:.0%} for d_c "
                 f"{'<=' if open_low else ''}{low:.3f} .. {'>=' if open_high else ''}{high:.3f}", fontsize=9)
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], fontsize=7, loc="best")


def plot_collapse(data: ScalingData, result: dict, png):
    """Raw and collapsed curves of both quantities (the paper's Figs. 7 and 8 with insets) and Fig. 9."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fits = result["fits"]
    fig, axes = plt.subplots(2, 3, figsize=(14, 8))
    for row, (name, ys, fit, sign) in enumerate(
        (("<M_max>/M0", data.m_max, fits["joint"], -1), ("<M_av>", data.m_av, fits["joint"], +1))
    ):
        exponent = fit.exponent if sign < 0 else fit.exponent2
        for r, d, y in zip(data.sizes, data.damage, ys):
            axes[row, 0].plot(d, y, label=f"R = {r:g}")
            x = (d - fit.d_c) * r**fit.inv_nu
            axes[row, 1].plot(x, y * r ** (-sign * exponent), label=f"R = {r:g}")
        axes[row, 0].set_xlabel("d")
        axes[row, 0].set_ylabel(name)
        axes[row, 0].axvspan(*result["window"], color="0.9")
        axes[row, 1].set_xlabel("(d - d_c) R^(1/nu)")
        axes[row, 1].set_ylabel(f"{name} R^({'-' if sign > 0 else ''}{'gamma' if sign > 0 else 'beta'}/nu)")
        w = (result["window"][1] - result["window"][0]) * data.sizes.max() ** fit.inv_nu / 2
        axes[row, 1].set_xlim(-w, w)
        for ax in axes[row, :2]:
            ax.set_yscale("log")
            ax.legend(fontsize=7)
    j = fits["joint"]
    axes[0, 1].set_title(f"joint: d_c = {j.d_c:.4f}, 1/nu = {j.inv_nu:.3f}, beta/nu = {j.exponent:.3f}", fontsize=9)
    axes[1, 1].set_title(f"gamma/nu = {j.exponent2:.3f}", fontsize=9)
    _plot_profile(axes[1, 2], result.get("profile"), j.d_c)
    s = result["dc_shift"]
    ax = axes[0, 2]
    if s is None:
        ax.set_axis_off()
        fig.tight_layout()
        fig.savefig(png, dpi=120)
        plt.close(fig)
        return png
    ax.errorbar(data.sizes, data.d_c - s.d_c_inf, data.d_c_err, fmt="o")
    rr = np.geomspace(data.sizes.min(), data.sizes.max(), 50)
    ax.plot(rr, s.A * rr ** (-s.inv_nu), "k--", label=f"A R^-{s.inv_nu:.3f}")
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlabel("R")
    ax.set_ylabel("d_c(R) - d_c(inf)")
    ax.set_title(f"d_c(inf) = {s.d_c_inf:.4f}" + (" (degenerate fit)" if s.degenerate else ""), fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png
