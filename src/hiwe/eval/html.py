"""``report.html``: one self-contained page per evaluation run (no server, no network).

The success table in the paper's layout, the failure breakdown and the counts (the same tables as ``report.md``),
the plots (embedded), then one card per episode, failures first: variant, task, seed, the instruction, the outcome
and failure reason, the pointer's answer, the plan text, the points picture (embedded for the first
``max_embedded`` episodes, linked after), and links to the episode's video and Rerun recording (relative paths,
so the run directory can be moved or copied whole). Written by ``hiwe report`` and ``hiwe eval`` (format
``html``).
"""

from __future__ import annotations

import base64
import html
import os
from pathlib import Path

from hiwe.eval.store import latest_by_key, read_records, results_path
from hiwe.eval.summary import Summary, counts_table, failures_table, success_table, summarize

HTML_FILE = "report.html"

_STYLE = """
body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1400px}
table{border-collapse:collapse;margin:8px 0 20px}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}
td:first-child,th:first-child{text-align:left}th{background:#eee}
.ep{border:1px solid #ccc;border-radius:6px;padding:10px;margin:10px 0;display:flex;gap:16px}
.ep.fail{border-left:6px solid #c33}.ep.ok{border-left:6px solid #3a3}.ep img{max-width:420px;height:auto}
pre{background:#f6f6f6;padding:6px;white-space:pre-wrap;max-height:220px;overflow:auto;font-size:12px}
.bad{color:#c33;font-weight:bold}.good{color:#2a2;font-weight:bold}.plots img{max-width:48%}
"""


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode()


def locate(path: str, run_dir: Path) -> Path | None:
    """An artefact path as stored in a record (absolute, or relative to where ``hiwe eval`` ran), found on disk;
    failing that, the same path under ``run_dir/artefacts`` (a run directory moved or copied); None if absent."""
    if not path:
        return None
    p = Path(path)
    if p.is_file():
        return p
    parts = p.parts
    if "artefacts" in parts:
        q = run_dir / Path(*parts[len(parts) - 1 - parts[::-1].index("artefacts"):])
        if q.is_file():
            return q
    return None


def _episode_card(r: dict, labels: dict[str, str], run_dir: Path, out: Path, embed: bool) -> str:
    info = r.get("info") or {}
    ok = bool(r.get("success"))
    art = {k: locate(v, run_dir) for k, v in (r.get("artefacts") or {}).items()}
    stage, reason = str(r.get("failed_stage") or "task check"), r.get("failure_reason") or ""
    outcome = ("<span class=good>SUCCESS</span>" if ok else
               f"<span class=bad>{html.escape((r.get('outcome') or 'failure').upper())}</span> at "
               f"{html.escape(stage)}: {html.escape(reason)}")
    links = []
    for key, name in (("video", "video"), ("recording", "Rerun recording (hiwe view)")):
        if art.get(key) is not None:
            links.append(f'<a href="{html.escape(os.path.relpath(art[key], out))}">{name}</a>')
    img = ""
    pic = art.get("points_picture")
    if pic is not None:
        src = _data_uri(pic) if embed else html.escape(os.path.relpath(pic, out))
        img = f'<div><img alt="points of {html.escape(r["key"])}" src="{src}"></div>'
    text = [f"<b>{html.escape(labels.get(r['config_hash'], r.get('variant', '')))}</b> &middot; "
            f"{html.escape(r['task'])} &middot; seed group {r['seed']}, episode {r['episode']} (seed "
            f"{r.get('episode_seed', '?')})",
            f"<div>instruction: <i>{html.escape(r.get('instruction') or '')}</i></div>",
            f"<div>outcome: {outcome}</div>", f"<div>{' &middot; '.join(links)}</div>" if links else ""]
    for key, title in (("pointer_answer", "pointer"), ("plan_text", "plan")):
        if info.get(key):
            text.append(f"<div>{title}:</div><pre>{html.escape(str(info[key]))}</pre>")
    cls = "ok" if ok else "fail"
    return f'<div class="ep {cls}" id="{html.escape(r["key"])}">{img}<div>{"".join(text)}</div></div>'


def write_html(results: str | Path, out_dir: str | Path, *, plots: dict[str, Path] | None = None,
               max_embedded: int = 40, summary: Summary | None = None) -> Path:
    """Write ``out_dir/report.html`` for ``results`` (a run directory or its results.jsonl).

    Args:
        results: the run's results.
        out_dir: where the page goes (its links are relative to it).
        plots: PNG plots to embed, title -> path.
        max_embedded: points pictures embedded in the page; the rest are linked.
        summary: the run's summary when already computed.

    Returns:
        The page's path.
    """
    rpath = results_path(results)
    run_dir, out = rpath.parent, Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    records = list(latest_by_key(read_records(rpath)).values())
    s = summary or summarize(records)
    labels = dict(s.variants)
    order = sorted(records, key=lambda r: (bool(r.get("success")), r["variant"], r["task"], r["seed"], r["episode"]))
    n_fail = sum(not r.get("success") for r in records)
    parts = [f"<!doctype html><html><head><meta charset=utf-8><title>hiwe evaluation: {html.escape(run_dir.name)}"
             f"</title><style>{_STYLE}</style></head><body>",
             f"<h1>Evaluation report</h1><p>Results: <code>{html.escape(str(rpath))}</code>; {len(records)} "
             f"episodes, {n_fail} not successful.</p>",
             f"<h2>Success rate % (mean &plusmn; std over seed groups)</h2>{_table(*success_table(s))}",
             f"<h2>Failures by stage (episodes)</h2>{_table(*failures_table(s))}",
             f"<h2>Seed groups x episodes per group</h2>{_table(*counts_table(s))}"]
    if plots:
        parts.append("<h2>Plots</h2><div class=plots>" + "".join(
            f'<img alt="{html.escape(t)}" src="{_data_uri(p)}">' for t, p in plots.items() if Path(p).is_file())
            + "</div>")
    parts.append("<h2>Episodes (failures first)</h2>")
    parts += [_episode_card(r, labels, run_dir, out, i < max_embedded) for i, r in enumerate(order)]
    parts.append("</body></html>")
    page = out / HTML_FILE
    page.write_text("\n".join(parts), encoding="utf-8")
    return page


__all__ = ["HTML_FILE", "locate", "write_html"]
