"""Write tables as Markdown, CSV and LaTeX (booktabs), and their plots with matplotlib (PNG and SVG)."""

from __future__ import annotations

import csv
import logging
from pathlib import Path
from typing import List, Optional

from labelprop.errors import ConfigError
from labelprop.report.tables import Cell, Table

log = logging.getLogger(__name__)


def _cells(table: Table, digits: Optional[int] = None) -> List[List[str]]:
    return [labels + [c.text(digits) for c in cells] for labels, cells in table.rows]


def _mark(cell: Cell, text: str, style: str) -> str:
    """Missing and failed cells stand out: ``**missing**`` in Markdown, ``\\textbf{missing}`` in LaTeX."""
    if cell.value is None and cell.mark in ("missing", "failed"):
        return f"**{text}**" if style == "md" else f"\\textbf{{{text}}}"
    return text


def markdown(table: Table) -> str:
    lines = [f"**{table.title}**", "", "| " + " | ".join(table.header) + " |", "|" + "---|" * len(table.header)]
    for labels, cells in table.rows:
        row = labels + [_mark(c, c.text(), "md") for c in cells]
        lines.append("| " + " | ".join(row) + " |")
    if table.caption:
        lines += ["", table.caption]
    return "\n".join(lines) + "\n"


def _tex(text: str) -> str:
    for a, b in (("\\", "\\textbackslash{}"), ("&", "\\&"), ("%", "\\%"), ("_", "\\_"), ("#", "\\#"),
                 ("Δ", "$\\Delta$")):
        text = text.replace(a, b)
    return text


def latex(table: Table) -> str:
    n_labels = len(table.rows[0][0]) if table.rows else 1
    spec = "l" * n_labels + "r" * (len(table.header) - n_labels)
    lines = ["\\begin{table}[ht]", "\\centering", f"\\begin{{tabular}}{{{spec}}}", "\\toprule",
             " & ".join(_tex(h) for h in table.header) + " \\\\", "\\midrule"]
    for labels, cells in table.rows:
        row = [_tex(x) for x in labels] + [_mark(c, _tex(c.text()), "tex") for c in cells]
        lines.append(" & ".join(row) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}", f"\\caption{{{_tex(table.title)}. {_tex(table.caption)}}}",
              f"\\label{{tab:{table.name}}}", "\\end{table}"]
    return "\n".join(lines) + "\n"


def write_csv(table: Table, path: Path) -> None:
    """CSV cells carry 4 decimals (the Markdown and LaTeX tables 1) and the marks as text."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(table.header)
        writer.writerows(_cells(table, digits=4))


def write_table(table: Table, out: Path) -> List[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{table.name}.md", out / f"{table.name}.csv", out / f"{table.name}.tex"]
    paths[0].write_text(markdown(table))
    write_csv(table, paths[1])
    paths[2].write_text(latex(table))
    return paths


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ConfigError("labelprop-report draws with matplotlib: pip install 'labelprop[report]'") from None
    return plt


def plot(table: Table, out: Path, formats: tuple = ("png", "svg")) -> List[Path]:
    """The measured table as a grouped bar chart (mIoU per target, one bar per row) or, for an ablation
    (``report.parameter``), the parameter against mIoU per target and against Hz."""
    plt = _pyplot()
    import numpy as np

    rows = list(table.series)
    columns = list(next(iter(table.series.values()), {}))
    if not rows or not columns:
        return []
    if table.parameter:
        order = sorted(rows, key=lambda r: _number(r.split(" / ")[0]))
        xs = [_number(r.split(" / ")[0]) for r in order]
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
        for col in columns:
            ax1.plot(xs, [_nan(table.series[r][col]) for r in order], marker="o", label=col)
        ax1.set_xlabel(table.parameter)
        ax1.set_ylabel("mIoU (%)")
        ax1.set_title("mIoU per evaluation target")
        ax1.legend(title="target")
        ax2.plot(xs, [_nan(table.hz.get(r)) for r in order], marker="s", color="black", label="mean over targets")
        ax2.set_xlabel(table.parameter)
        ax2.set_ylabel("frames per second (Hz)")
        ax2.set_title("Speed")
        ax2.legend()
        for ax in (ax1, ax2):
            ax.grid(alpha=0.3)
    else:
        fig, ax1 = plt.subplots(figsize=(max(6.0, 1.1 * len(columns) + 2), 4.2 + 0.2 * len(rows)))
        width = 0.8 / len(rows)
        x = np.arange(len(columns))
        for i, row in enumerate(rows):
            values = [_nan(table.series[row][c]) for c in columns]
            ax1.bar(x + (i - (len(rows) - 1) / 2) * width, values, width, label=row)
            for xi, v in zip(x, values):
                if np.isnan(v):  # a missing or failed job is marked on the chart too
                    ax1.text(xi + (i - (len(rows) - 1) / 2) * width, 0.5, "×", ha="center", color="red")
        ax1.set_xticks(x, columns)
        ax1.set_xlabel("evaluation target")
        ax1.set_ylabel("mIoU (%)")
        # below the axes: inside, the legend of long row names hides bars
        ax1.legend(title="row", fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)
        ax1.grid(axis="y", alpha=0.3)
    fig.suptitle(table.title)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    return save(fig, [out / f"{table.name}.{fmt}" for fmt in formats])


def save(fig, paths: List[Path], dpi: int = 120) -> List[Path]:
    """Write ``fig`` to each path (the format from its suffix) and close it; SVG text stays text."""
    plt = _pyplot()
    with plt.rc_context({"svg.fonttype": "none"}):
        for path in paths:
            fig.savefig(path, dpi=dpi, bbox_inches="tight")  # keeps outer legends and axis labels
    plt.close(fig)
    return paths


def _nan(value: Optional[float]) -> float:
    return float("nan") if value is None else float(value)


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return float("nan")
