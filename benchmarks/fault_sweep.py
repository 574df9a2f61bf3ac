"""The rotor-fault severity sweep of tc1 (issue 15) from a campaign folder: a figure and a table.

The campaign: ``slung campaign --scenario tc1 --seeds N --vary fault.loss=0.05:0.30:6 --out DIR``
(rotor 2 of Agent 1 loses 5 .. 30 % of its speed at 28 s, turbulence and sensor noise by seed).
This script reads DIR/runs.parquet (or the stored parts of an unfinished campaign) and writes

* FIGURE (default docs/tc1_fault_sweep.png): e_p_av, e_p_max and e_v_av against the speed loss,
  per controller the mean over the seeds with its 95 % bootstrap interval (stats.bootstrap_ci)
  and every run as a dot; the formation-keeping threshold on e_p_max as a dashed line;
* on stdout a Markdown table per severity: each controller's mean [95 % CI] of e_p_max and
  e_p_av, the runs with an error (diverged), and how many seeds kept the formation.

"Keeps the formation" (our criterion, not the paper's): the run finished without an error and
its e_p_max, the largest distance of an agent from its slot over the flight, stayed below
KEEP_M = half the 10 m separation (formation_separation_ned_m of tc1): beyond it an agent is
nearer the other agent's slot line than its own and the cables' geometry is lost.

Usage: python benchmarks/fault_sweep.py DIR [DIR ...] [--figure docs/tc1_fault_sweep.png] [--max-seed N]
"""
from __future__ import annotations

import argparse
import glob
import math
import sys
from pathlib import Path

import numpy as np

KEEP_M = 5.0  # m, half of tc1's 10 m separation (see the docstring)
COL = "vary.fault.loss"
SHOWN = (("e_p_av", "m"), ("e_p_max", "m"), ("e_v_av", "m/s"))
COLOURS = {"baseline": "tab:blue", "l1": "tab:red"}


def load_rows(folder: Path) -> list[dict]:
    """The campaign's rows: runs.parquet when it is complete, else the stored parts."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    files = [folder / "runs.parquet"] if (folder / "runs.parquet").exists() else \
        [Path(f) for f in sorted(glob.glob(str(folder / "parts" / "*.parquet")))]
    if not files:
        raise SystemExit(f"fault_sweep: {folder}: no runs.parquet and no parts/*.parquet")
    table = pa.concat_tables([pq.read_table(f) for f in files], promote_options="default")
    d = table.to_pydict()
    rows = [dict(zip(d, vals)) for vals in zip(*d.values())]
    if not rows or COL not in rows[0]:
        raise SystemExit(f"fault_sweep: {folder}: the rows have no column {COL!r} (not a fault.loss sweep)")
    return rows


def _ci(x):
    from ground_station.campaign.stats import bootstrap_ci
    return bootstrap_ci(x) if len(x) >= 2 else (math.nan, math.nan)


def table(rows: list[dict]) -> str:
    ctrls = sorted({r["controller"] for r in rows}, key=lambda c: (c != "baseline", c))
    levels = sorted({r[COL] for r in rows})
    head = ["speed loss"] + [f"{c} e_p_max [m]" for c in ctrls] + [f"{c} e_p_av [m]" for c in ctrls] + \
           [f"{c} kept" for c in ctrls]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v in levels:
        cells = [f"{100 * v:.0f} %"]
        for k in ("e_p_max", "e_p_av"):
            for c in ctrls:
                x = [r[k] for r in rows if r[COL] == v and r["controller"] == c and not r["error"]]
                lo, hi = _ci(x)
                cells.append("-" if not x else f"{np.mean(x):.3g}" + ("" if math.isnan(lo) else f" [{lo:.3g}, {hi:.3g}]"))
        for c in ctrls:
            g = [r for r in rows if r[COL] == v and r["controller"] == c]
            kept = sum(1 for r in g if not r["error"] and r["e_p_max"] < KEEP_M)
            err = sum(1 for r in g if r["error"])
            cells.append(f"{kept}/{len(g)}" + (f" ({err} diverged)" if err else ""))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ctrls = sorted({r["controller"] for r in rows}, key=lambda c: (c != "baseline", c))
    per_point = {}
    for r in rows:
        per_point.setdefault((r[COL], r["controller"]), set()).add(r["seed"])
    lo, hi = min(map(len, per_point.values())), max(map(len, per_point.values()))
    seeds = f"{lo}" if lo == hi else f"{lo}-{hi}"
    fig, axes = plt.subplots(1, len(SHOWN), figsize=(12, 3.8))
    for ax, (k, unit) in zip(axes, SHOWN):
        for c in ctrls:
            ok = [r for r in rows if r["controller"] == c and not r["error"]]
            x = np.array([r[COL] for r in ok]) * 100.0
            y = np.array([r[k] for r in ok])
            ax.plot(x, y, ".", alpha=0.35, color=COLOURS.get(c))
            levels = np.unique(x)
            mean = np.array([y[x == v].mean() for v in levels])
            ci = np.array([_ci(y[x == v]) for v in levels])
            ax.plot(levels, mean, "-o", ms=4, color=COLOURS.get(c), label=c)
            known = np.isfinite(ci[:, 0])  # an interval needs >= 2 seeds at the point
            if known.any():
                ax.fill_between(levels, np.where(known, ci[:, 0], mean), np.where(known, ci[:, 1], mean),
                                where=known, color=COLOURS.get(c), alpha=0.2)
        if k == "e_p_max":
            ax.axhline(KEEP_M, ls="--", color="k", lw=0.8, label=f"{KEEP_M:g} m (half the separation)")
        ax.set_xlabel("rotor 2 of Agent 1: speed loss [%]")
        ax.set_ylabel(f"{k} [{unit}]")
        ax.grid(True, alpha=0.4)
    axes[1].legend(fontsize=8)
    fig.suptitle(f"tc1, rotor fault at 28 s: mean and 95 % bootstrap interval over {seeds} seeds per point")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, nargs="+", help="the campaign's --out folder (several: their rows "
                                                           "pooled, e.g. 5-30 % and 40-90 % sweeps)")
    ap.add_argument("--figure", type=Path, default=Path("docs/tc1_fault_sweep.png"))
    ap.add_argument("--max-seed", type=int, default=None,
                    help="leave out rows of higher seeds (a folder keeps every run it stored, also those of an "
                         "interrupted larger campaign)")
    a = ap.parse_args(argv)
    rows = [r for f in a.folder for r in load_rows(f) if a.max_seed is None or r["seed"] <= a.max_seed]
    figure(rows, a.figure)
    print(table(rows))
    n = {(r[COL], r["controller"]) for r in rows}
    print(f"\n{len(rows)} runs, {len(n)} (severity, controller) cells, seeds {sorted({r['seed'] for r in rows})}; "
          f"figure {a.figure}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
