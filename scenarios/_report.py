"""Small helpers shared by the built-in scenarios' reports: output folder, atomic text files,
CSV and Markdown tables, number formatting."""

from __future__ import annotations

import csv
import io
import os
import tempfile
from pathlib import Path

import numpy as np

from tracksynth.scene import TracksynthError


def output_dir(path) -> Path:
    """``path`` as a folder to write into, created if needed."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise TracksynthError(f"--out {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_text(path: Path, text: str) -> None:
    """Write ``text`` so that a reader never sees a half-written file (temp file + rename)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def csv_text(header: list[str], rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def markdown_table(header: list[str], rows: list[list]) -> str:
    cell = lambda v: str(v).replace("|", "\\|").replace("\n", " ")  # noqa: E731
    lines = ["| " + " | ".join(map(cell, header)) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(map(cell, r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def fmt(v, sig: int = 4) -> str:
    """A number to ``sig`` significant digits keeping trailing zeros; '' for None or NaN."""
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    v = float(v)
    if not np.isfinite(v):
        return ""
    return f"{v:#.{sig}g}".rstrip(".")


def fmt_point(p) -> str:
    if p is None:
        return ""
    return "(" + ", ".join(f"{float(c):g}" for c in p) + ")"
