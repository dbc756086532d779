"""Histograms of a campaign (matplotlib, the ``sim`` extra): clearance minus buffer and separation, per family."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["histograms"]


def histograms(out_dir: Path, summary: dict[str, Any]) -> list[Path]:
    """Write ``clearance_<family>.png`` and ``separation_<family>.png`` into ``out_dir``; return their paths.

    Clearance is ``clearance - buffer_m`` (m; < 0: the buffer was entered; clipped at 50 m), separation the scene's
    minimum distance between two UAVs (m, clipped at 100 m) with the criterion marked.  Scenes without a value
    (no obstacles) are left out.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for fam in summary["families"]:
        recs = [r for r in summary["scenes"] if r["family"] == fam]
        for key, stem, label, mark, top in (
            ("clearance_minus_buffer_m", "clearance", "clearance - buffer (m); < 0: buffer entered", 0.0, 50.0),
            ("separation_min_m", "separation", "minimum separation (m)", None, 100.0),
        ):
            solv = [min(r[key], top) for r in recs if r.get(key) is not None and r["solvable"]]
            unsolv = [min(r[key], top) for r in recs if r.get(key) is not None and not r["solvable"]]
            label += f"; values above {top:.0f} m in the last bin"
            if not solv and not unsolv:
                continue
            fig, ax = plt.subplots(figsize=(6.4, 3.6))
            ax.hist([solv, unsolv], bins=30, stacked=True, label=["solution exists", "no solution"],
                    color=["tab:blue", "tab:orange"])
            if mark is None:
                reqs = {r.get("separation_required_m") for r in recs if r.get("separation_required_m") is not None}
                mark = min(reqs) if reqs else None
            if mark is not None:
                ax.axvline(mark, color="tab:red", linestyle="--", label="criterion")
            ax.set_xlabel(label)
            ax.set_ylabel("scenes")
            ax.set_title(f"{fam}: {len(solv) + len(unsolv)} scenes")
            ax.legend(fontsize="small")
            fig.tight_layout()
            p = out_dir / f"{stem}_{fam}.png"
            fig.savefig(p, dpi=90)
            plt.close(fig)
            written.append(p)
    return written
