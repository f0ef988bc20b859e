"""DataFrames -> the tables under results/<profile>/: CSV, Markdown and LaTeX, written atomically."""
from __future__ import annotations

import tempfile
from pathlib import Path

import pandas as pd

from benchmark.store import tracking
from benchmark.store.files import atomic_write_text


def _shown(df: pd.DataFrame) -> pd.DataFrame:
    """The printed columns (run keys and row names stay in the CSV), empty cells as None."""
    shown = df.drop(columns=[c for c in ("run_keys", "run_ids", "row") if c in df.columns])
    return shown.astype(object).where(shown.notna(), None)


def write_table(df: pd.DataFrame, out_dir: Path, stem: str, caption: str, floatfmt: str = ".1f",
                note: str = "") -> None:
    """``stem``.csv (every column, 4 decimals), .md and .tex (``floatfmt``, empty cells as -);
    ``note`` is a line printed under the caption in the Markdown and LaTeX tables."""
    # run ids are this store's (an imported run has a new one): the CSV names runs by their run keys
    atomic_write_text(out_dir / f"{stem}.csv", df.drop(columns=[c for c in ("run_ids",) if c in df.columns])
                      .to_csv(index=False, float_format="%.4f"))
    shown = _shown(df)
    head = f"{caption}\n\n" + (f"{note}\n\n" if note else "")
    atomic_write_text(out_dir / f"{stem}.md",
                      head + shown.to_markdown(index=False, floatfmt=floatfmt, missingval="-") + "\n")
    full_caption = f"{caption} {note}".strip()
    atomic_write_text(out_dir / f"{stem}.tex", df.drop(columns=[c for c in ("run_keys", "run_ids", "row") if c in df.columns])
                      .to_latex(index=False, float_format=f"%{floatfmt}", na_rep="-", caption=full_caption,
                                label=f"tab:{stem}"))


def copy_text_artifact(run_id: str, name: str, dest: Path) -> str | None:
    """A run's text artifact ``name`` written to ``dest``; its text, or None when the run has none."""
    client = tracking.client()
    if not any(a.path == name for a in client.list_artifacts(run_id)):
        return None
    with tempfile.TemporaryDirectory() as tmp:
        text = Path(client.download_artifacts(run_id, name, tmp)).read_text()
    atomic_write_text(dest, text)
    return text
