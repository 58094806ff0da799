"""table3.md: our tracking errors beside the paper's Table 3, with FLC/PI and II/I ratios."""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..loop.system import is_reference
from .render import render

# Table 3 of the paper, "MSE value [cm]" (unit ambiguous: see table3.md).
PAPER_TABLE3 = {("I", "pi"): 26.9, ("I", "flc"): 17.6, ("II", "pi"): 51.9, ("II", "flc"): 22.7}
RATIOS = (("FLC/PI, Scenario I", ("I", "flc"), ("I", "pi")),
          ("FLC/PI, Scenario II", ("II", "flc"), ("II", "pi")),
          ("II/I, PI", ("II", "pi"), ("I", "pi")),
          ("II/I, FLC", ("II", "flc"), ("I", "flc")))


def _fmt(x: float | None, digits: int = 1) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def _pm(r: dict, key: str, digits: int = 1) -> str:
    std = r.get(f"{key}_std")
    return "" if std is None else f" +- {std:.{digits}f}"


def _row(key: tuple[str, str], r: dict) -> dict[str, str]:
    ttc = key[1].upper() + (" (reference)" if is_reference(key[1]) else "")
    return {"scenario": key[0], "ttc": ttc, "paper": _fmt(PAPER_TABLE3.get(key)),
            "mse": _fmt(r["mse_cm2"]) + _pm(r, "mse_cm2"),
            "rmse": _fmt(r["rmse_cm"], 2) + _pm(r, "rmse_cm", 2),
            "max_error": _fmt(r["max_error_cm"]), "clearance": _fmt(r["min_clearance_m"], 3),
            "collision": str(r["collision"]), "seeds": str(len(r.get("seeds", [r["seed"]])))}


def table3_markdown(records: Sequence[dict]) -> str:
    """Our MSE (cm^2) and RMSE (cm) beside the paper's Table 3, with FLC/PI and II/I."""
    ours = {(r["scenario"], r["controller"]): r for r in records}

    def get(key: tuple[str, str], metric: str) -> float | None:
        return ours[key][metric] if key in ours else None

    ratios = [{"label": label,
               "paper": _fmt(_ratio(PAPER_TABLE3[a], PAPER_TABLE3[b]), 2),
               "mse": _fmt(_ratio(get(a, "mse_cm2"), get(b, "mse_cm2")), 2),
               "rmse": _fmt(_ratio(get(a, "rmse_cm"), get(b, "rmse_cm")), 2)}
              for label, a, b in RATIOS]
    # the paper's TTCs first, then the references (registered TTCs, docs/extending.md)
    keys = sorted(ours, key=lambda k: (k[0], is_reference(k[1]), k[1]))
    rows = [_row(key, ours[key]) for key in keys]
    references = sorted({k[1].upper() for k in keys if is_reference(k[1])})
    return render("table3.md.j2", rows=rows, ratios=ratios, references=references)


__all__ = ["PAPER_TABLE3", "table3_markdown"]
