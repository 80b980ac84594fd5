"""Evaluation plots as PNG files: error CDFs, predictions vs truth, RP density, RP-count study, loss.

Headless by construction: figures are built with `matplotlib.figure.Figure` (Agg canvas), never
pyplot, so no display and no global backend switch are needed.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from pipeline.errors import InputError
from pipeline.floors import floor_file_name
from pipeline.grid import GridSpec, cell_mean
from pipeline.metrics import error_cdf
from pipeline.text import sanitize_for_terminal

DPI = 120


def _map_figsize(width_m: float, height_m: float, extra_w: float = 1.5) -> tuple[float, float]:
    """A figure size whose axes keep the floor's aspect (longest side ≈ 7 in)."""
    scale = 7.0 / max(width_m, height_m, 1e-6)
    return max(3.0, width_m * scale) + extra_w, max(2.5, height_m * scale) + 1.0


def plot_text(text: str) -> str:
    """Text from data (an SSID, a file name) made safe for a title or label: control characters as
    `\\xNN` (one line; no glyph the font lacks, which matplotlib would name in a warning on the
    terminal) and `$` escaped (matplotlib reads `$…$` as mathtext: an SSID "$\\frac{$" raised)."""
    return sanitize_for_terminal(text).replace("$", r"\$")


def save_png(fig: Any, path: str | Path, *, tight_layout: bool = False, **savefig: Any) -> Path:
    """Write a figure as PNG (creating its directory); an unwritable path is a one-line InputError.

    Laying out text warns once per character the font lacks ("Glyph 128246 (…) missing from
    font(s) DejaVu Sans": an emoji or CJK SSID; the PNG shows a box): silenced here, the one place
    figures are laid out and drawn (`tight_layout` runs `fig.tight_layout()` first).
    """
    path = Path(path)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Glyph \d+ .*missing from", category=UserWarning)
        if tight_layout:
            fig.tight_layout()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fig.savefig(path, **{"format": "png", **savefig})  # PNG whatever the name ends in (`-o map.out`)
        except OSError as exc:
            raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path


def _save(fig: Figure, path: str | Path) -> Path:
    return save_png(fig, path, dpi=DPI, bbox_inches="tight")


def plot_error_cdf(errors: Mapping[str, np.ndarray], path: str | Path, title: str = "Localisation error CDF",
                   paper_mae: float | None = None) -> Path:
    """Empirical CDF of Euclidean errors, one step line per named model/run."""
    fig = Figure(figsize=(6.4, 4.2))
    ax = fig.add_subplot()
    for name, e in errors.items():
        x, f = error_cdf(e)
        if len(x):
            ax.step(np.concatenate([[0.0], x]), np.concatenate([[0.0], f]), where="post",
                    label=f"{plot_text(name)} (median {np.median(x):.2f} m)")
    if paper_mae is not None:
        ax.axvline(paper_mae, color="grey", ls=":", label=f"paper MAE {paper_mae} m (per coordinate)")
    ax.set_xlabel("Euclidean error (m)")
    ax.set_ylabel("fraction of test points")
    ax.set_ylim(0, 1.01)
    ax.set_xlim(left=0)
    ax.grid(alpha=0.3)
    ax.set_title(plot_text(title))
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def plot_predictions(labels: np.ndarray, predictions: np.ndarray, path: str | Path,
                     title: str = "Predicted vs reference positions") -> Path:
    """Reference points, predictions and the error segment between them (map frame, metres)."""
    both = np.vstack([labels, predictions])
    span = both.max(axis=0) - both.min(axis=0)
    fig = Figure(figsize=_map_figsize(float(span[0]), float(span[1]), extra_w=0.5))
    ax = fig.add_subplot()
    for (x0, y0), (x1, y1) in zip(labels, predictions, strict=True):
        ax.plot([x0, x1], [y0, y1], color="tab:red", lw=0.6, alpha=0.6)
    ax.scatter(labels[:, 0], labels[:, 1], s=8, label="reference", color="tab:blue")
    ax.scatter(predictions[:, 0], predictions[:, 1], s=8, marker="x", label="predicted", color="tab:orange")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(plot_text(title))
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_rp_density(xy: np.ndarray, path: str | Path, cell: float = 0.33,
                    title: str = "Reference points per cell") -> Path:
    """RP count per floor cell (the shared cell grid; empty cells blank) with the RP positions."""
    xy = np.asarray(xy, float)
    spec = GridSpec.covering(xy, cell=cell)
    _, count = cell_mean(spec, xy[:, 0], xy[:, 1], np.ones(len(xy)))
    shown = np.where(count > 0, count, np.nan)
    fig = Figure(figsize=_map_figsize(spec.nx * cell, spec.ny * cell))
    ax = fig.add_subplot()
    extent = (spec.x0, spec.x0 + spec.nx * cell, spec.y0, spec.y0 + spec.ny * cell)
    im = ax.imshow(shown, origin="lower", extent=extent, cmap="viridis", interpolation="nearest")
    ax.scatter(xy[:, 0], xy[:, 1], s=2, color="white", alpha=0.5)
    fig.colorbar(im, ax=ax, label=f"RPs per {cell:g} m cell", shrink=0.8)
    area = float((count > 0).sum()) * cell * cell
    stats = f"{len(xy)} RPs, {len(xy) / max(area, 1e-9):.2f} RP/m² over {area:.1f} m² sampled"
    ax.set_title(f"{plot_text(title)}\n{stats}")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    return _save(fig, path)


def plot_rp_study(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """MAE (and mean Euclidean error) against the share of RPs used, with the paper's relative curve.

    `rows` are `studies.rp_count_study` rows: fraction, rp, mae, mean (metres).
    """
    fig = Figure(figsize=(6.4, 4.2))
    ax = fig.add_subplot()
    frac = np.array([r["fraction"] for r in rows], float)
    mae = np.array([r["mae"] for r in rows], float)
    mean = np.array([r["mean"] for r in rows], float)
    labels = [f"{round(100 * f)} %\n{r['rp']} RP" for f, r in zip(frac, rows, strict=True)]
    ax.plot(frac, mae, "o-", label="MAE (paper metric)")
    ax.plot(frac, mean, "s--", label="mean Euclidean error")
    full = mae[np.argmax(frac)]
    paper = {1.0: 1.0, 0.5: 1.6, 0.25: 2.6}  # the paper: +60 % at half, +160 % at a quarter
    px = np.array(sorted(paper))
    ax.plot(px, [full * paper[p] for p in px], "k:", label="paper's relative increase (scaled)")
    ax.set_xticks(frac, labels)
    ax.invert_xaxis()
    ax.set_xlabel("training data (share of RPs)")
    ax.set_ylabel("error (m)")
    ax.set_title("Reference point count effect")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_loss(history: Sequence[Mapping[str, float]], path: str | Path,
              title: str = "Model training loss") -> Path:
    """Training and validation loss per epoch (model.json's history)."""
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    ep = [h["epoch"] for h in history]
    ax.plot(ep, [h["train_loss"] for h in history], label="training")
    ax.plot(ep, [h["val_loss"] for h in history], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (normalised targets)")
    ax.set_yscale("log")
    ax.set_title(plot_text(title))
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


def plot_predictions_by_floor(labels: np.ndarray, predictions: np.ndarray, floor: np.ndarray | None,
                              path: str | Path) -> list[Path]:
    """`plot_predictions`, one PNG per floor (NAME.floor<F>.png) when the rows are on several."""
    path = Path(path)
    if floor is None or len(np.unique(floor)) < 2:
        return [plot_predictions(labels, predictions, path)]
    out = []
    for f in np.unique(floor):
        rows = floor == f
        out.append(plot_predictions(labels[rows], predictions[rows], floor_file_name(path, int(f)),
                                    title=f"Predicted vs reference positions, floor {f}"))
    return out
