"""Figures of a sweep table: a heat map over two grid keys, distributions over sampled keys, ratios against ``none``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from dc_servo_friction.sweep.spec import SweepSpec
from dc_servo_friction.sweep.summary import METRIC, with_ratio_vs_none

if TYPE_CHECKING:
    import pandas as pd


def _heat(frame: pd.DataFrame, x: str, y: str, *, value: str, title: str, path: Path) -> Path:
    import matplotlib.pyplot as plt

    grid = frame.pivot_table(index=y, columns=x, values=value, aggfunc="median")
    fig, ax = plt.subplots(figsize=(6, 4.5))
    image = ax.imshow(grid.to_numpy(), origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(grid.shape[1]), [f"{v:.3g}" for v in grid.columns], rotation=45)
    ax.set_yticks(range(grid.shape[0]), [f"{v:.3g}" for v in grid.index])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(title)
    fig.colorbar(image, ax=ax, label=value)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _hist(frame: pd.DataFrame, column: str, title: str, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for mode, rows in frame.groupby("mode"):
        values = rows[column].dropna()
        if len(values):
            ax.hist(values, bins=min(30, max(5, len(values) // 3)), alpha=0.6, label=str(mode))
    ax.set_xlabel(column)
    ax.set_ylabel("runs")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _scatter(frame: pd.DataFrame, key: str, column: str, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for mode, rows in frame.groupby("mode"):
        ax.plot(rows[key], rows[column], "o", ms=3, label=str(mode))
    ax.set_xlabel(key)
    ax.set_ylabel(column)
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_sweep(frame: pd.DataFrame, spec: SweepSpec, out_dir: Path) -> list[Path]:
    """Write the figures of the table into ``out_dir``; return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    ratios = with_ratio_vs_none(frame) if "none" in set(frame["mode"]) else None
    grid_keys = [g.key for g in spec.grids if all(isinstance(v, (int, float)) for v in g.values)]
    if len(grid_keys) >= 2:
        x, y = grid_keys[0], grid_keys[1]
        for mode in spec.modes:
            rows = frame[frame["mode"] == mode]
            written.append(
                _heat(rows, x, y, value=METRIC, title=f"{METRIC}: {mode}", path=out_dir / f"heat_{mode}.png")
            )
            if ratios is not None and mode != "none":
                r = ratios[ratios["mode"] == mode]
                written.append(
                    _heat(
                        r, x, y, value="ratio_vs_none", title=f"none / {mode}", path=out_dir / f"heat_ratio_{mode}.png"
                    )
                )
    elif len(grid_keys) == 1:
        written.append(_scatter(frame, grid_keys[0], METRIC, out_dir / "grid.png"))
    if spec.samples:
        written.append(_hist(frame, METRIC, f"{METRIC} over {spec.n} samples", out_dir / "distribution.png"))
        for s in spec.samples:
            name = s.key.replace(".", "_")
            written.append(_scatter(frame, s.key, METRIC, out_dir / f"sample_{name}.png"))
    if ratios is not None and len(ratios):
        written.append(
            _hist(ratios, "ratio_vs_none", "RMS error of none / RMS error of the mode", out_dir / "ratio.png")
        )
    return written
