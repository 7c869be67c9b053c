"""A campaign folder's results: the summary table and the figures (`fcservice report FOLDER`).

Summary per law × scenario × vehicle: runs, success rate (not diverged) with its Wilson 95 %
interval, and over the successful runs the position RMSE's mean, p50 and p95 with bootstrap
95 % intervals (2 000 resamples, seeded) and the worst. Figures: the CDF of position RMSE per
law, box plots per law, the failure rate against each sampled parameter (binned), and the
worst run of each law re-simulated from its (campaign, index, seed) and drawn against its
reference.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fcservice.campaign.spec import Campaign, load_campaign

__all__ = ["CAMPAIGN_FILE", "REPORT_FILE", "bootstrap_interval", "campaign_of", "is_campaign_folder",
           "read_runs", "summarise", "wilson_interval", "worst_runs", "write_report"]

CAMPAIGN_FILE = "campaign.json"
REPORT_FILE = "report.md"
SUMMARY_FILE = "summary.json"
_Z95 = 1.959963984540054
_RESAMPLES = 2000


def is_campaign_folder(path: Path) -> bool:
    return path.is_dir() and (path / CAMPAIGN_FILE).is_file()


def campaign_of(folder: Path) -> Campaign:
    """The campaign a folder was flown from (its file and the command's overrides)."""
    settings = json.loads((folder / CAMPAIGN_FILE).read_text())
    campaign = load_campaign(settings.pop("file"))
    overrides = {k: v for k, v in settings.items() if v is not None}
    return dataclasses.replace(campaign, _points={}, **overrides)


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """The Wilson score 95 % interval of a rate successes / n."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    centre = (p + _Z95**2 / (2 * n)) / (1 + _Z95**2 / n)
    half = _Z95 * math.sqrt(p * (1 - p) / n + _Z95**2 / (4 * n * n)) / (1 + _Z95**2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def bootstrap_interval(values: np.ndarray, statistic: Any, seed: int = 0) -> tuple[float, float]:
    """A percentile-bootstrap 95 % interval of `statistic` (a function of a 1-D array → float)."""
    if len(values) < 2:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    resampled = values[rng.integers(0, len(values), (_RESAMPLES, len(values)))]
    stats = statistic(resampled, axis=1)
    return float(np.percentile(stats, 2.5)), float(np.percentile(stats, 97.5))


def _p95(a: np.ndarray, axis: int | None = None) -> Any:
    return np.percentile(a, 95, axis=axis)


Columns = dict[str, np.ndarray]


def read_runs(path: Path) -> Columns:
    """A runs table (Parquet) as columns of numpy arrays."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}


def _cells(table: Columns) -> list[tuple[tuple[str, str, str], np.ndarray]]:
    """(law, scenario, vehicle) and the mask of its rows, in the table's order."""
    keys = list(zip(table["law"], table["scenario"], table["vehicle"]))
    return [(key, np.array([k == key for k in keys])) for key in dict.fromkeys(keys)]


def summarise(table: Columns) -> list[dict[str, Any]]:
    """One summary row per (law, scenario, vehicle) of a runs table."""
    rows = []
    diverged = table["diverged"].astype(bool)
    for (law, scenario, vehicle), mask in _cells(table):
        n = int(mask.sum())
        rmse = table["rmse_position"][mask & ~diverged].astype(float)
        low, high = wilson_interval(len(rmse), n)
        row: dict[str, Any] = {"law": law, "scenario": scenario, "vehicle": vehicle, "runs": n,
                               "success_rate": len(rmse) / n, "success_low": low, "success_high": high}
        for name, statistic in (("mean", np.mean), ("p50", np.median), ("p95", _p95)):
            row[f"rmse_{name}"] = float(statistic(rmse)) if len(rmse) else math.nan
            row[f"rmse_{name}_low"], row[f"rmse_{name}_high"] = bootstrap_interval(rmse, statistic)
        row["rmse_worst"] = float(rmse.max()) if len(rmse) else math.nan
        rows.append(row)
    return rows


def _cell(value: float, low: float, high: float, digits: int = 3) -> str:
    if not math.isfinite(value):
        return "–"
    if not math.isfinite(low):
        return f"{value:.{digits}f}"
    return f"{value:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _markdown(campaign: Campaign, rows: list[dict[str, Any]], figures: list[str]) -> str:
    lines = [f"# Campaign {campaign.name}", "", campaign.title, "",
             f"{campaign.samples} samples ({campaign.sampling}, seed {campaign.seed}) per law × scenario × "
             f"vehicle; {campaign.output} output; fault: {campaign.fault}. Success: not diverged "
             "(envelope rule, numeric guards, finite plant). RMSE: position RMSE J_x + J_y + J_z [m] "
             "of the successful runs; [95 % interval]: Wilson for the rate, bootstrap otherwise.", "",
             "| law | scenario | vehicle | runs | success | RMSE mean | RMSE p50 | RMSE p95 | worst |",
             "|---|---|---|---:|---|---|---|---|---:|"]
    for row in rows:
        lines.append(
            f"| {row['law']} | {row['scenario']} | {row['vehicle']} | {row['runs']} | "
            f"{_cell(100 * row['success_rate'], 100 * row['success_low'], 100 * row['success_high'], 1)} % | "
            f"{_cell(row['rmse_mean'], row['rmse_mean_low'], row['rmse_mean_high'])} | "
            f"{_cell(row['rmse_p50'], row['rmse_p50_low'], row['rmse_p50_high'])} | "
            f"{_cell(row['rmse_p95'], row['rmse_p95_low'], row['rmse_p95_high'])} | "
            f"{_cell(row['rmse_worst'], math.nan, math.nan)} |")
    lines += ["", *[f"![{Path(f).stem}]({f})" for f in figures], ""]
    return "\n".join(lines)


def _figures(campaign: Campaign, table: Columns, folder: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = folder / "figures"
    out.mkdir(exist_ok=True)
    laws = list(dict.fromkeys(table["law"]))
    diverged = table["diverged"].astype(bool)
    rmse_all = table["rmse_position"].astype(float)
    names = []

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for law in laws:
        rmse = np.sort(rmse_all[(table["law"] == law) & ~diverged])
        n = int((table["law"] == law).sum())
        if len(rmse):   # the CDF over all runs: diverged runs never reach it (it tops at the success rate)
            ax.step(rmse, np.arange(1, len(rmse) + 1) / n, where="post", label=law)
    ax.set_xscale("log")
    ax.set(xlabel="position RMSE [m] (log)", ylabel="fraction of runs", title="CDF of position RMSE per law")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "rmse_cdf.png", dpi=110)
    plt.close(fig)
    names.append("figures/rmse_cdf.png")

    fig, ax = plt.subplots(figsize=(7, 4.5))
    data = [rmse_all[(table["law"] == law) & ~diverged] for law in laws]
    ax.boxplot([d if len(d) else [np.nan] for d in data], tick_labels=laws, whis=(5, 95), showfliers=True)
    ax.set_yscale("log")
    ax.set(ylabel="position RMSE [m] (log)", title="Position RMSE per law (successful runs; whiskers p5–p95)")
    ax.tick_params(axis="x", rotation=30)
    fig.tight_layout()
    fig.savefig(out / "rmse_box.png", dpi=110)
    plt.close(fig)
    names.append("figures/rmse_box.png")

    parameters = [f"{s}.{k}" for s, k in campaign.sampled if f"{s}.{k}" in table]
    if parameters:
        columns = 3
        rows = math.ceil(len(parameters) / columns)
        fig, axes = plt.subplots(rows, columns, figsize=(4 * columns, 2.8 * rows), squeeze=False)
        for ax, name in zip(axes.flat, parameters):
            values = table[name].astype(float)
            distinct = np.unique(values)
            if len(distinct) <= 8:   # a few values (a rotor, a delay): one point per value
                edges = np.concatenate([distinct, [np.inf]])
                centres = distinct
            else:                    # eight bins of equal count
                edges = np.quantile(values, np.linspace(0, 1, 9))
                centres = 0.5 * (edges[1:] + edges[:-1])
            for law in laws:
                mask = table["law"] == law
                bins = np.clip(np.searchsorted(edges, values[mask], side="right") - 1, 0, len(centres) - 1)
                failed = diverged[mask]
                rate = [failed[bins == b].mean() if (bins == b).any() else np.nan for b in range(len(centres))]
                ax.plot(centres, 100 * np.array(rate), marker=".", label=law)
            ax.set(xlabel=name, ylabel="failed [%]")
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(parameters):]:
            ax.axis("off")
        axes.flat[0].legend(fontsize=7)
        fig.suptitle("Failure rate against each sampled parameter")
        fig.tight_layout()
        fig.savefig(out / "failure_vs_parameter.png", dpi=100)
        plt.close(fig)
        names.append("figures/failure_vs_parameter.png")

    names.append(_worst_trajectories(campaign, table, out))
    return names


def worst_runs(table: Columns) -> list[dict[str, Any]]:
    """The worst run of each law (as a row): its earliest divergence, else its largest RMSE."""
    worst = []
    diverged = table["diverged"].astype(bool)
    for law in dict.fromkeys(table["law"]):
        rows = np.flatnonzero(table["law"] == law)
        failed = rows[diverged[rows]]
        pick = (failed[np.argmin(table["diverged_at"][failed])] if len(failed)
                else rows[np.nanargmax(table["rmse_position"][rows])])
        worst.append({name: column[pick] for name, column in table.items()})
    return worst


def _worst_trajectories(campaign: Campaign, table: Columns, out: Path) -> str:
    import matplotlib.pyplot as plt

    from fcservice.campaign.flight import fly_chunk
    from plant.scenario import load_scenario

    worst = worst_runs(table)
    fig, axes = plt.subplots(2, len(worst), figsize=(3.2 * len(worst), 6), squeeze=False)
    for column, row in enumerate(worst):
        scenario = next(load_scenario(s) for s in campaign.scenarios if load_scenario(s).name == row["scenario"])
        spec = campaign.run(scenario, row["vehicle"], int(row["index"]))
        log = fly_chunk(scenario, row["law"], [spec], output=campaign.output, rate_hz=campaign.rate_hz,
                        duration=campaign.duration, record=True).logs[0]
        top, bottom = axes[0, column], axes[1, column]
        top.plot(log.y_ref[:, 0], log.y_ref[:, 1], "k--", lw=0.8, label="reference")
        top.plot(log.y[:, 0], log.y[:, 1], lw=1.0, label="flown")
        status = f"diverged ({row['divergence']}) at {row['diverged_at']:.1f} s" if row["diverged"] \
            else f"RMSE {row['rmse_position']:.3f} m"
        top.set(title=f"{row['law']} #{int(row['index'])}\n{status}", xlabel="x [m]", ylabel="y [m]")
        top.axis("equal")
        bottom.plot(log.t, log.y_ref[:, 2], "k--", lw=0.8)
        bottom.plot(log.t, log.y[:, 2], lw=1.0)
        bottom.set(xlabel="t [s]", ylabel="z [m]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Worst run of each law, re-simulated from its seed")
    fig.tight_layout()
    fig.savefig(out / "worst_runs.png", dpi=100)
    plt.close(fig)
    return "figures/worst_runs.png"


def write_report(folder: Path) -> Path:
    """Summary (``summary.json``), figures and ``report.md`` of a campaign folder; the report's path."""
    from fcservice.campaign.engine import RUNS_FILE

    campaign = campaign_of(folder)
    table = read_runs(folder / RUNS_FILE)
    rows = summarise(table)
    (folder / SUMMARY_FILE).write_text(json.dumps(rows, indent=2))
    figures = _figures(campaign, table, folder)
    report = folder / REPORT_FILE
    report.write_text(_markdown(campaign, rows, figures))
    return report
