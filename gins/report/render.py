"""The report as a terminal table (the paper's Tables 3-4 layout) and a self-contained HTML page."""

from __future__ import annotations

import base64
import html
from pathlib import Path

ROWS = [("vs_ahrs", "heading", "Heading (deg)"), ("vs_ahrs", "pitch", "Pitch (deg)"), ("vs_ahrs", "roll", "Roll (deg)"),
        ("vs_gps", "east", "East (m)"), ("vs_gps", "north", "North (m)"), ("vs_gps", "up", "Up (m)")]
TRUTH_ROWS = [("vs_truth", q, f"{q.capitalize()} ({'deg' if q in ('heading', 'pitch', 'roll') else 'm'})")
              for q in ("heading", "pitch", "roll", "east", "north", "up")]


def _cell(m, group, q, stat="rmse"):
    v = m.get(group, {}).get(q, {}).get(stat)
    return "-" if v is None else f"{v:.4f}"


def _diverged(m) -> str:
    t = m.get("diverged_at_s")
    return "diverged at t = " + ("?" if t is None else f"{t:.0f} s")


def table_rows(metrics: dict, rows) -> list[list[str]]:
    filters = list(metrics["filters"])
    out = [["RMSE", *filters]]
    for group, q, label in rows:
        if any(q in metrics["filters"][f].get(group, {}) for f in filters):
            out.append([label, *(_diverged(metrics["filters"][f]) if metrics["filters"][f].get("diverged")
                                 else _cell(metrics["filters"][f], group, q) for f in filters)])
    return out


DIVE_COLUMNS = [("dive", "dive", "{:d}"), ("dac_e", "DAC east [m/s]", "{:+.4f}"), ("dac_e_std", "+-", "{:.4f}"),
                ("dac_n", "DAC north [m/s]", "{:+.4f}"), ("dac_n_std", "+-", "{:.4f}"),
                ("truth_dac_e", "truth east", "{:+.4f}"), ("truth_dac_n", "truth north", "{:+.4f}"),
                ("max_depth", "max depth [m]", "{:.0f}"), ("closure_e_m", "closure E [m]", "{:+.1f}"),
                ("closure_n_m", "closure N [m]", "{:+.1f}")]


def dive_rows(metrics: dict) -> list[list[str]]:
    """The per-dive table of the first filter that has one."""
    for f, m in metrics["filters"].items():
        if m.get("dives"):
            cols = [c for c in DIVE_COLUMNS if c[0] in m["dives"][0]]
            out = [[f"{f}: {c[1]}" if i == 0 else c[1] for i, c in enumerate(cols)]]
            for d in m["dives"]:
                out.append([fmt.format(d[k]) if d.get(k) is not None and d[k] == d[k] else "-" for k, _, fmt in cols])
            return out
    return []


def terminal_table(metrics: dict, title: str, rows=ROWS, styled: bool = False) -> str:
    """The table (``rows``: ROWS, TRUTH_ROWS or "dives") as text, "" when it has no rows."""
    from gins.cli.terminal import table

    t = table_rows(metrics, rows) if rows != "dives" else dive_rows(metrics)
    if len(t) <= 1:
        return ""
    return table(title, t[0], t[1:], styled)


def _html_table(metrics: dict, rows, title: str) -> str:
    t = table_rows(metrics, rows) if rows != "dives" else dive_rows(metrics)
    if len(t) <= 1:
        return ""
    head = "".join(f"<th>{html.escape(c)}</th>" for c in t[0])
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in t[1:])
    return f"<h2>{html.escape(title)}</h2><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _stats_table(metrics: dict) -> str:
    parts = []
    for f, m in metrics["filters"].items():
        rows = []
        for group in ("vs_ahrs", "vs_gps", "vs_holdout_gps", "vs_truth"):
            for q, s, in _flat(m.get(group, {})):
                rows.append(f"<tr><td>{group[3:]}</td><td>{html.escape(q)}</td>" + "".join(
                    f"<td>{s[k]:.4f}</td>" for k in ("rmse", "mean", "std", "max", "p95")) + f"<td>{s['n']}</td></tr>")
        cons = m.get("consistency", {})
        extra = f"<li>{_diverged(m)}: no error statistics</li>" if m.get("diverged") else ""
        uw = m.get("vs_truth", {}).get("underwater")
        if uw:
            extra += (f"<li>underwater: {100 * uw['inside_3sigma']:.1f}% of the epochs have east and north errors "
                      f"inside 3 sigma</li>")
        for k, v in cons.get("nis", {}).items():
            extra += (f"<li>NIS {html.escape(k)}: mean {v['mean']:.2f} (dof {v['dof']}), 95% band "
                      f"[{v['band95'][0]:.2f}, {v['band95'][1]:.2f}], {'inside' if v['inside'] else 'outside'}</li>")
        if "nees" in cons:
            v = cons["nees"]
            extra += (f"<li>NEES (diagonal, {v['dof']} states): mean {v['mean']:.2f}, 95% band "
                      f"[{v['band95'][0]:.2f}, {v['band95'][1]:.2f}]</li>")
        parts.append(f"<h3>{html.escape(f)}</h3><table><thead><tr><th>against</th><th>quantity</th><th>RMSE</th>"
                     f"<th>mean</th><th>std</th><th>max</th><th>p95</th><th>n</th></tr></thead><tbody>"
                     f"{''.join(rows)}</tbody></table><ul>{extra}</ul>")
    return "<h2>All statistics</h2>" + "".join(parts)


def _flat(group: dict, prefix: str = ""):
    """(name, stats) pairs of a metrics group, nested groups (underwater, current) flattened."""
    for q, s in group.items():
        if not isinstance(s, dict):
            continue
        if "rmse" in s:
            if s["rmse"] is not None:
                yield prefix + q, s
        else:
            yield from _flat(s, f"{prefix}{q} ")


def html_report(metrics: dict, figures: list[str], title: str, source: str) -> str:
    imgs = []
    for p in figures:
        data = base64.b64encode(Path(p).read_bytes()).decode()
        imgs.append(f'<figure><img alt="{html.escape(Path(p).stem)}" src="data:image/png;base64,{data}">'
                    f"<figcaption>{html.escape(Path(p).stem)}</figcaption></figure>")
    css = ("body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
           "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:4px 10px;"
           "text-align:right}td:first-child,th:first-child{text-align:left}img{max-width:100%}")
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'>"
            f"<title>{html.escape(title)}</title><style>{css}</style></head><body>"
            f"<h1>{html.escape(title)}</h1><p>Reference log: {html.escape(source)}</p>"
            + _html_table(metrics, ROWS, "Accuracy against the references (the paper's Tables 3-4)")
            + _html_table(metrics, TRUTH_ROWS, "Accuracy against the simulator's truth")
            + _html_table(metrics, "dives", "Dives: depth-averaged current (smoothed, +-1 sigma)")
            + _stats_table(metrics) + "<h2>Figures</h2>" + "".join(imgs) + "</body></html>")
