"""Campaign statistics, paired differences against the AIFTSMC, and the plots.

Per controller: mean, median, 95 % CI and failure rates; the paired differences compare the
same conditions per flight index.

CI of a mean: Student t on the flights (finite values only); CI of a rate: Wilson score.
A paired difference decides "wins"/"loses" only when its 95 % CI excludes zero, else "tie".
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

# metric column -> (label, better: "lower" | "higher")
METRICS = {
    "formation_rms_worst_m": ("formation RMS, worst follower axis [m]", "lower"),
    "leader_rms_m": ("leader tracking RMS [m]", "lower"),
    "min_separation_m": ("min separation [m]", "higher"),
    "min_clearance_m": ("min obstacle clearance [m]", "higher"),
    "coverage_pct": ("coverage [%]", "higher"),
    "max_tilt_deg": ("flown tilt peak [deg]", "lower"),
}
# swept condition -> (label, severity of a row)
SEVERITIES = {
    "wind_scale": ("paper wind scale [x]", lambda r: r["wind_scale"]),
    "turbulence_scale": ("Dryden-like turbulence scale [x]", lambda r: r["turbulence_scale"]),
    "gust_scale": ("gust scale [x]", lambda r: r["gust_scale"]),
    "mass_mismatch": ("|plant mass / model mass - 1|", lambda r: abs(r["mass_factor"] - 1.0)),
    "estimator_scale": ("estimate error scale [x] (0 = ideal)", lambda r: r["estimator_scale"]),
    "setpoint_delay_s": ("setpoint latency [s]", lambda r: r["setpoint_delay_s"]),
    "rotor_loss": ("thrust lost by one rotor [fraction]", lambda r: r.get("rotor_loss", 0.0)),
}


def mean_ci(x) -> tuple[float, float, float]:
    """Return (mean, low, high): the mean of the finite values and its 95 % Student-t CI."""
    x = np.asarray([v for v in x if isinstance(v, float) and math.isfinite(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan, math.nan
    m = float(np.mean(x))
    if x.size < 2:
        return m, math.nan, math.nan
    h = float(stats.t.ppf(0.975, x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))
    return m, m - h, m + h


def wilson(k: int, n: int) -> tuple[float, float, float]:
    """Return (rate, low, high): ``k / n`` and its 95 % Wilson score interval."""
    if n == 0:
        return math.nan, math.nan, math.nan
    z = 1.959963984540054
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return p, max(0.0, c - h), min(1.0, c + h)


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Summarise result rows: per controller statistics and the paired differences to AIFTSMC."""
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    per: dict[str, Any] = {}
    for c in ctrls:
        rs = [r for r in rows if r["controller"] == c]
        d: dict[str, Any] = {"flights": len(rs)}
        d["check_failure_rate"] = wilson(sum(not r["all_passed"] for r in rs), len(rs))
        d["safety_failure_rate"] = wilson(sum(bool(r["safety_failed"]) for r in rs), len(rs))
        for col in METRICS:
            vals = [r.get(col) for r in rs]
            fin = [v for v in vals if isinstance(v, float) and math.isfinite(v)]
            d[col] = {"mean_ci": mean_ci(vals),
                      "median": float(np.median(fin)) if fin else math.nan, "n": len(fin)}
        per[c] = d
    paired: dict[str, Any] = {}
    if "aiftsmc" in ctrls:
        base = {int(r["index"]): r for r in rows if r["controller"] == "aiftsmc"}
        for c in ctrls:
            if c == "aiftsmc":
                continue
            other = {int(r["index"]): r for r in rows if r["controller"] == c}
            common = sorted(set(base) & set(other))
            pc: dict[str, Any] = {"pairs": len(common)}
            for col, (_, better) in METRICS.items():
                diffs = [other[i][col] - base[i][col] for i in common
                         if _finite(other[i].get(col)) and _finite(base[i].get(col))]
                m, lo, hi = mean_ci(diffs)
                if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0.0 <= hi:
                    verdict = "tie"
                else:
                    other_better = (m < 0) == (better == "lower")
                    verdict = "AIFTSMC loses" if other_better else "AIFTSMC wins"
                pc[col] = {"diff_mean_ci": (m, lo, hi), "n": len(diffs), "verdict": verdict}
            paired[c] = pc
    return {"controllers": per, "paired_vs_aiftsmc": paired}


def _finite(v) -> bool:
    return isinstance(v, float) and math.isfinite(v)


def _f(v: float, nd: int = 3) -> str:
    return "—" if not math.isfinite(v) else f"{v:.{nd}f}"


def markdown(summary: dict[str, Any]) -> str:
    """Format a :func:`summarise` result as the Markdown table of ``summary.md``."""
    per = summary["controllers"]
    lines = ["| controller | flights | fails a check: rate [95 % CI] | safety failure: rate "
             "[95 % CI] | " + " | ".join(f"{lab}: mean [95 % CI] / median"
                                          for lab, _ in METRICS.values()) + " |",
             "|---" * (3 + len(METRICS)) + "|"]
    for c, d in per.items():
        fr, sr = d["check_failure_rate"], d["safety_failure_rate"]
        cells = [c, str(d["flights"]),
                 f"{100 * fr[0]:.0f} % [{100 * fr[1]:.0f}, {100 * fr[2]:.0f}]",
                 f"{100 * sr[0]:.0f} % [{100 * sr[1]:.0f}, {100 * sr[2]:.0f}]"]
        for col in METRICS:
            m, lo, hi = d[col]["mean_ci"]
            nd = 1 if col in ("coverage_pct", "max_tilt_deg") else 3
            cells.append(f"{_f(m, nd)} [{_f(lo, nd)}, {_f(hi, nd)}] / {_f(d[col]['median'], nd)}")
        lines.append("| " + " | ".join(cells) + " |")
    if summary["paired_vs_aiftsmc"]:
        lines += ["", "Paired differences (controller - AIFTSMC, same conditions per flight "
                      "index), mean [95 % CI], and the verdict:", "",
                  "| controller | pairs | " + " | ".join(lab for lab, _ in METRICS.values())
                  + " |", "|---" * (2 + len(METRICS)) + "|"]
        for c, pc in summary["paired_vs_aiftsmc"].items():
            cells = [c, str(pc["pairs"])]
            for col in METRICS:
                m, lo, hi = pc[col]["diff_mean_ci"]
                nd = 1 if col in ("coverage_pct", "max_tilt_deg") else 3
                cells.append(f"{_f(m, nd)} [{_f(lo, nd)}, {_f(hi, nd)}] {pc[col]['verdict']}")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_summary(rows: list[dict[str, Any]], out_dir: Path, plots: bool = True) -> dict:
    """Write ``summary.json``, ``summary.md`` and (``plots``) the figures; return the summary."""
    out_dir = Path(out_dir)
    s = summarise(rows)
    (out_dir / "summary.json").write_text(json.dumps(s, indent=2, default=float))
    (out_dir / "summary.md").write_text(markdown(s))
    if plots:
        write_plots(rows, out_dir)
    return s


def write_plots(rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    """Plot each metric's distribution per controller into ``out_dir``; return the PNG paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    paths = []
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for ax, (col, (lab, _)) in zip(axes.flat, METRICS.items()):
        data = [[r[col] for r in rows if r["controller"] == c and _finite(r.get(col))]
                for c in ctrls]
        ax.boxplot(data, tick_labels=ctrls, showfliers=True)
        ax.set_title(lab, fontsize=10)
        ax.tick_params(axis="x", labelrotation=20)
        ax.grid(alpha=0.3)
    fig.suptitle(f"campaign: {len(rows)} flights")
    fig.tight_layout()
    paths.append(out_dir / "boxplots.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(2, 4, figsize=(20, 8))
    for ax in axes.flat[len(SEVERITIES):]:
        ax.set_visible(False)
    for ax, (lab, sev) in zip(axes.flat, SEVERITIES.values()):
        vals = np.array([sev(r) for r in rows], dtype=float)
        edges = np.unique(np.quantile(vals, np.linspace(0, 1, 5)))
        for c in ctrls:
            rs = [r for r in rows if r["controller"] == c]
            x, y = [], []
            for lo, hi in zip(edges[:-1], edges[1:]):
                b = [r for r in rs if lo <= sev(r) <= hi]
                if b:
                    x.append(0.5 * (lo + hi))
                    y.append(100.0 * sum(not r["all_passed"] for r in b) / len(b))
            ax.plot(x, y, marker="o", label=c)
        ax.set_xlabel(lab)
        ax.set_ylabel("flights failing a check [%]")
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("failure rate vs severity (quartile bins of each swept condition)")
    fig.tight_layout()
    paths.append(out_dir / "failure_vs_severity.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
