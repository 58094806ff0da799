"""claims.md: the claims x readings matrix, Table 3 per reading and the findings, from the
study's claims.json values (testbench/study/outputs.py); wording in claims.md.j2."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .render import render

SYMBOL = {"holds": "holds", "fails": "**fails**", "undecided": "undecided", "no data": "-"}
PAPER = {"I/pi": 26.9, "I/flc": 17.6, "II/pi": 51.9, "II/flc": 22.7}
COLOUR = {"holds": "tab:green", "fails": "tab:red", "undecided": "tab:olive", "no data": "w"}


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def plot_matrix(data: dict[str, Any], ax: Any = None) -> Any:
    """Claims (rows) x readings (columns), coloured by verdict."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    ids = [r["id"] for r in data["readings"]]
    claims = list(data["claims"])
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(
        figsize=(1.2 + 0.55 * len(ids), 0.8 + 0.45 * len(claims)))
    for j, rid in enumerate(ids):
        for i, c in enumerate(claims):
            v = data["matrix"][rid][c]["verdict"]
            ax.add_patch(Rectangle((j, i), 1, 1, color=COLOUR[v], ec="k", lw=0.5))
    ax.set_xlim(0, len(ids))
    ax.set_ylim(len(claims), 0)
    ax.set_xticks([j + 0.5 for j in range(len(ids))], ids, rotation=60, fontsize=7)
    ax.set_yticks([i + 0.5 for i in range(len(claims))], claims)
    ax.set_title("claims x readings: green holds, red fails, olive undecided", fontsize=9)
    fig.tight_layout()
    return fig


def _context(data: dict[str, Any]) -> dict[str, Any]:
    ids = [r["id"] for r in data["readings"]]
    matrix = [{"claim": c, "text": t, "cells": [SYMBOL[data["matrix"][r][c]["verdict"]]
                                                for r in ids]}
              for c, t in data["claims"].items()]
    default = [{"claim": c, "text": t, **data["matrix"]["D"][c]}
               for c, t in data["claims"].items()]
    t3 = [{"reading": row["reading"],
           "cells": [f"{_fmt(row['ours'][cell]['mse_cm2'], '.0f')} / "
                     f"{_fmt(row['ours'][cell]['rmse_cm'], '.1f')} / "
                     f"{_fmt(row['ours'][cell]['mae_cm'], '.1f')}" for cell in PAPER],
           "distance": {m: _fmt(d, ".2f") for m, d in row["distance"].items()}}
          for row in data["table3"]]
    changed = {r: [c for c in data["claims"]
                   if data["matrix"][r][c]["verdict"] != data["matrix"]["D"][c]["verdict"]]
               for r in ids[1:]}
    return {"data": data, "ids": ids, "readings": data["readings"], "matrix": matrix,
            "default": default, "t3": t3, "paper": PAPER, "changed": changed}


def write_claims_report(data: dict[str, Any], out: Path) -> None:
    import matplotlib.pyplot as plt

    (out / "figures").mkdir(parents=True, exist_ok=True)
    fig = plot_matrix(data)
    fig.savefig(out / "figures" / "claims_matrix.png", dpi=110)
    plt.close(fig)
    (out / "claims.md").write_text(render("claims.md.j2", **_context(data)))


__all__ = ["plot_matrix", "write_claims_report"]
