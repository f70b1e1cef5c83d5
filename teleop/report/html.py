"""``teleop report DIR``: every run (offline or live) and sweep under DIR on one self-contained HTML page.

The page leads with the architectures side by side (each with the paper's
controller, anfis-dob, beside the others): tracking, force tracking, drift,
the channel's energy, transparency and delay robustness, joined on
(architecture, controller) from whatever DIR holds; then the figures
(``teleop.report.figures``, embedded as PNG), then the full tables. Figures
need matplotlib; without it the page has the tables only and says so.
"""

from __future__ import annotations

import argparse
import base64
import html
import sys
from pathlib import Path
from typing import Any

from teleop.report.study import SimRun, Study, Sweep, collect, rank, robustness, stable_up_to

PAPER_CONTROLLER = "anfis-dob"

# (key in a run's metrics, column title, scale, format)
TRACKING = (
    ("slave_impedance_rmse_m", "slave impedance RMSE [mm]", 1e3, "{:.3f}"),
    ("master_slave_rmse_m", "master-slave RMSE [mm]", 1e3, "{:.2f}"),
    ("force_rmse_n", "force RMSE [N]", 1.0, "{:.3f}"),
    ("position_drift_m", "drift [mm]", 1e3, "{:.2f}"),
    ("channel_energy_min_j", "channel energy min [J]", 1.0, "{:.3f}"),
)

CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1400px; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f0f0f0; } td.name { text-align: left; }
tr.paper td { font-weight: 600; background: #f4f8ff; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
.note { color: #666; font-size: 0.9em; }
"""

# Run in the browser: marks the page checked once every figure decoded (what the test reads back).
CHECK = """
window.addEventListener("load", () => {
  const imgs = Array.from(document.images);
  const ok = imgs.filter((i) => i.complete && i.naturalWidth > 0).length;
  document.body.dataset.figures = `${ok}/${imgs.length}`;
  document.body.dataset.tables = String(document.querySelectorAll("table").length);
  document.body.dataset.checked = "yes";
});
"""


def _fmt(v: Any, scale: float = 1.0, fmt: str = "{:.3g}") -> str:
    if v is None or isinstance(v, str):
        return "-" if v is None else html.escape(v)
    if isinstance(v, bool):
        return "yes" if v else "no"
    return fmt.format(v * scale)


def _table(head: list[str], rows: list[list[str]], classes: list[str] | None = None) -> str:
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    for i, row in enumerate(rows):
        cls = f' class="{classes[i]}"' if classes and classes[i] else ""
        cells = "".join(f'<td class="name">{c}</td>' if j < 2 else f"<td>{c}</td>" for j, c in enumerate(row))
        out.append(f"<tr{cls}>{cells}</tr>")
    return "\n".join([*out, "</table>"])


def _order(keys: set[tuple[str, str]]) -> list[tuple[str, str]]:
    return sorted(keys, key=lambda k: (rank(k[0]), k[0], k[1] != PAPER_CONTROLLER, k[1]))


def side_by_side(study: Study) -> str:
    """The headline table: one row per (architecture, controller)."""
    track: dict[tuple[str, str], dict[str, Any]] = {}
    trans: dict[tuple[str, str], dict[str, Any]] = {}
    for run in study.runs:
        if run.live:  # the headline compares the offline runs; live ones are in their own tables
            continue
        for c, m in run.results.items():
            target = trans if run.chirp else track
            target.setdefault((run.architecture, c), m)
    robust: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for sw in study.sweeps:
        for k, cells in robustness(sw).items():
            robust.setdefault(k, cells)
    keys = _order(set(track) | set(trans) | set(robust))
    if not keys:
        return "<p>No runs or sweeps found.</p>"
    head = ["architecture", "controller", *(t for _, t, _, _ in TRACKING), "|Z_t/Z_e| error [dB]",
            "phase error [deg]", "no divergence up to [s]", "diverged at the largest delay [%]"]  # fmt: skip
    rows, classes = [], []
    for k in keys:
        m, tr, cells = track.get(k, {}), trans.get(k, {}).get("transparency") or {}, robust.get(k)
        row = [html.escape(k[0]), html.escape(k[1])]
        if m.get("diverged"):
            row += ["diverged"] * len(TRACKING)
        else:
            row += [_fmt(m.get(key), s, f) for key, _, s, f in TRACKING]
        row += [_fmt(tr.get("magnitude_error_db"), 1.0, "{:.1f}"), _fmt(tr.get("phase_error_deg"), 1.0, "{:.0f}")]
        if cells:
            top = stable_up_to(cells)
            row += ["none" if top is None else f"{top:g}", f"{100.0 * cells[-1]['diverged']:.0f}"]
        else:
            row += ["-", "-"]
        rows.append(row)
        classes.append("paper" if k[1] == PAPER_CONTROLLER else "")
    return _table(head, rows, classes)


def _run_tables(runs: list[SimRun]) -> str:
    parts = []
    for r in runs:
        head = ["run", "controller", "slave imp [mm]", "master imp [mm]", "m-s [mm]", "force [N]", "DOB [N m]",
                "drift [mm]", "E_ch [J]", "E_ch min [J]", "E_op [J]", "E_env [J]", "diverged"]  # fmt: skip
        rows = []
        for c, m in r.results.items():
            rows.append([html.escape(r.label), html.escape(c), _fmt(m.get("slave_impedance_rmse_m"), 1e3, "{:.3f}"),
                         _fmt(m.get("master_impedance_rmse_m"), 1e3, "{:.3f}"),
                         _fmt(m.get("master_slave_rmse_m"), 1e3, "{:.2f}"), _fmt(m.get("force_rmse_n")),
                         _fmt(m.get("dob_rmse_nm")), _fmt(m.get("position_drift_m"), 1e3, "{:.2f}"),
                         _fmt(m.get("channel_energy_j")), _fmt(m.get("channel_energy_min_j")),
                         _fmt(m.get("operator_energy_j")), _fmt(m.get("environment_energy_j")),
                         _fmt(bool(m.get("diverged")))])  # fmt: skip
        kind = ("live " if r.live else "") + ("transparency (chirp)" if r.chirp else "run")
        parts.append(f"<h3>{html.escape(r.label)}: {html.escape(r.architecture)}, {kind}</h3>" + _table(head, rows))
    return "\n".join(parts)


def _sweep_table(sw: Sweep) -> str:
    x_name = sw.delay_axis() or "-"
    head = ["architecture", "controller", x_name, "runs", "diverged [%]", "m-s median [mm]", "p10", "p90"]
    rows = []
    for (arch, c), cells in sorted(robustness(sw).items()):
        for cell in cells:
            rows.append([html.escape(arch), html.escape(c), f"{cell['x']:g}", str(cell["runs"]),
                         f"{100 * cell['diverged']:.0f}", _fmt(cell["median"], 1e3, "{:.2f}"),
                         _fmt(cell["p10"], 1e3, "{:.2f}"), _fmt(cell["p90"], 1e3, "{:.2f}")])  # fmt: skip
    return f"<h3>{html.escape(sw.label)}: {len(sw.rows)} runs</h3>" + _table(head, rows)


def _figures(study: Study) -> tuple[list[tuple[str, bytes]], str | None]:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return [], "no figures: they need matplotlib (pip install -e '.[figures]')"
    from teleop.report import figures as reportfig

    figs: list[tuple[str, bytes | None]] = []
    plain = [r for r in study.runs if not r.chirp and not r.live]
    controllers = sorted({c for r in plain for c in r.results}, key=lambda c: (c != PAPER_CONTROLLER, c))
    for c in controllers[:2]:
        figs.append((f"Tracking and force tracking ({c})", reportfig.tracking(plain, c)))
    figs.append(("Transparency", reportfig.transparency([r for r in study.runs if r.chirp and not r.live])))
    for sw in study.sweeps:
        figs.append((f"Delay-robustness map ({sw.label})", reportfig.robustness_map(sw)))
    return [(t, png) for t, png in figs if png is not None], None


def render(study: Study) -> str:
    """The whole page as one HTML string."""
    figs, why = _figures(study)
    body = [f"<h1>Teleoperation report: {html.escape(str(study.root))}</h1>",
            f'<p class="note">{len(study.runs)} runs, {len(study.sweeps)} sweeps. Rows in bold: the paper\'s '
            f"controller ({PAPER_CONTROLLER}). Transparency from the chirp runs (Lawrence 1993: Z_t = Z_e when "
            "transparent); robustness from the sweeps (the first numeric axis).</p>",
            "<h2>Architectures side by side</h2>", side_by_side(study), "<h2>Figures</h2>"]  # fmt: skip
    if why:
        body.append(f'<p class="note">{html.escape(why)}</p>')
    for title, png in figs:
        data = base64.b64encode(png).decode()
        body.append(f'<h3>{html.escape(title)}</h3><img alt="{html.escape(title)}" src="data:image/png;base64,{data}">')
    if study.runs:
        body += ["<h2>Runs</h2>", _run_tables(study.runs)]
    if study.sweeps:
        body += ["<h2>Sweeps</h2>", *(_sweep_table(sw) for sw in study.sweeps)]
    if study.problems:
        items = "".join(f"<li>{html.escape(p)}</li>" for p in study.problems)
        body.append(f"<h2>Skipped</h2><ul>{items}</ul>")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>Teleoperation report</title>'
            f"<style>{CSS}</style><script>{CHECK}</script></head>\n<body>\n" + "\n".join(body)
            + "\n</body></html>\n")  # fmt: skip


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="turn the runs and sweeps under DIR into one HTML page",
        description="Collect every teleop sim folder (metrics.json) and sweep folder (summary.json, sweep.csv) "
        "under DIR and write one self-contained HTML page: the architectures side by side, figures, tables.",
    )
    p.add_argument("dir", type=Path, metavar="DIR", help="folder of runs and sweeps (e.g. the --out of teleop compare)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="HTML file (default: DIR/report.html)")


def write(root: Path, out: Path | None = None) -> tuple[Path, Study]:
    """Collect ``root`` and write its page to ``out`` (default ``root/report.html``)."""
    study = collect(root)
    path = out or root / "report.html"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(study), encoding="utf-8")
    return path, study


def main(args: argparse.Namespace) -> int:
    if not args.dir.is_dir():
        print(f"teleop report: {args.dir} is not a folder", file=sys.stderr)
        return 2
    path, study = write(args.dir, args.out)
    print(f"teleop report: {len(study.runs)} runs, {len(study.sweeps)} sweeps; wrote {path}")
    for p in study.problems:
        print(f"teleop report: skipped {p}", file=sys.stderr)
    return 0
