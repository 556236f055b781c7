"""``report.html``: the evaluation as one page a person opens.

Written by ``python -m moim.eval`` (and so ``moim run``) beside ``metrics.json``, from the same
report and rollouts. Top to bottom: the verdict lines, the 3D replay (:mod:`moim.viewer`),
the overall metrics per controller with the study's Table 5.2 beside them, then per reference
its metrics, its comparisons and its plots, the learning curves, any other block of
``metrics.json``, and the thresholds, definitions and provenance.

The tables are made from ``metrics.json``'s keys, not from a fixed list: a metric (or a block
of metrics, a nested dict) that a later moim adds to a controller's ``overall`` or
``per_reference`` entries gets its own rows, and a new top-level block its own section,
without this module changing. Units come from the key's suffix (``_m`` shown in cm,
``_rad``, ``_s``, ``_rad_s3``; ``*_share``, ``*_frac``, ``success_rate`` as %), definitions
from the report's ``definitions``.

The page is one file with everything inline (plots as PNG data, three.js, the replay and its
data): it opens from a plain file with no network, and can be moved or mailed alone. Only
the MP4 links point beside it, into ``videos/``.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from moim.errors import InputError
from moim.eval.protocol import STUDY_TABLE
from moim.motion.reference import ReferenceMotion
from moim.motion.rollout import Rollout
from moim.robots import RobotSpec

PAGE = "report.html"
# metrics.json keys this page lays out itself; any other top-level key gets a generic section
LAID_OUT = ("format", "version", "policy", "summary", "thresholds", "definitions")
LAID_OUT += ("controllers", "comparisons", "meta", "artifacts")
STUDY_COLUMN = "the study (Table 5.2: its 3 evaluation videos)"
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")

esc = html.escape


# ---- values -------------------------------------------------------------------------------


SHARES = ("_share", "_frac", "success_rate")  # shown as %: shares of frames, fractions
UNIT_SUFFIXES = ("_m", "_rad_s3", "_rad", "_s", *SHARES)


def unit_key(key: str, sub: str | None) -> str:
    """The key whose suffix gives a value's unit: a nested value's own key where that names
    one (``robot_vs_person.wrist_error_m``), else its block's (``joint_mae_rad.joint1``)."""
    return sub if sub is not None and sub.endswith(UNIT_SUFFIXES) else key


def format_value(key: str, v: Any) -> str:
    """One metric value as text, in the unit its key's suffix names (HTML-escaped)."""
    if v is None:
        return "&ndash;"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        if v != v or v in (float("inf"), float("-inf")):
            return esc(str(v))
        if key.endswith("_m"):
            return f"{100 * v:.2f} cm"
        if key.endswith("_rad_s3"):
            return f"{v:.1f} rad/s&sup3;"
        if key.endswith("_rad"):
            return f"{v:.4f} rad"
        if key.endswith("_s"):
            return f"{v:.3f} s"
        if key.endswith(SHARES):
            return f"{100 * v:.1f} %"
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        if all(not isinstance(x, (dict, list)) for x in v):
            return esc(", ".join(str(x) for x in v)) or "&ndash;"
        return esc(json.dumps(v)[:200])
    if isinstance(v, dict):
        return esc(json.dumps(v)[:200])
    return esc(str(v))


def _rows(blocks: Sequence[Mapping[str, Any]]) -> list[tuple[str, str | None]]:
    """(key, sub-key or None) of every metric in ``blocks``, first appearance first; a dict
    value gives a header row and one row per sub-key."""
    rows: list[tuple[str, str | None]] = []
    for b in blocks:
        for k, v in b.items():
            if isinstance(v, dict):
                if (k, None) not in rows:
                    rows.append((k, None))
                rows += [(k, s) for s in v if (k, s) not in rows]
            elif (k, None) not in rows:
                rows.append((k, None))
    return sorted(rows, key=lambda r: [x for x, _ in rows].index(r[0]))


def metrics_table(
    columns: Mapping[str, Mapping[str, Any]],
    definitions: Mapping[str, str],
    caption: str = "",
    extra: Mapping[str, Mapping[str, str]] | None = None,
) -> str:
    """A table with one column per entry of ``columns`` (controller -> metrics dict), one row
    per metric key found in any of them; ``extra``: more columns (name -> key -> HTML)."""
    extra = dict(extra or {})
    heads = "".join(f"<th>{esc(c)}</th>" for c in [*columns, *extra])
    body = []
    for key, sub in _rows(list(columns.values())):
        name = key if sub is None else sub
        title = definitions.get(key, "")
        cells = []
        for block in columns.values():
            v = block.get(key)
            if sub is None and isinstance(v, dict):
                cells.append("<td></td>")
            elif sub is None:
                cells.append(f"<td>{format_value(key, v)}</td>")
            else:
                vv = v.get(sub) if isinstance(v, dict) else None
                cells.append(f"<td>{format_value(unit_key(key, sub), vv)}</td>")
        cells += [f"<td>{col.get(key, '') if sub is None else ''}</td>" for col in extra.values()]
        cls = ' class="sub"' if sub is not None else ""
        tip = f' title="{esc(title)}"' if title else ""
        body.append(f"<tr{cls}><td{tip}>{esc(str(name))}</td>{''.join(cells)}</tr>")
    cap = f"<caption>{esc(caption)}</caption>" if caption else ""
    return (
        f"<table>{cap}<thead><tr><th>metric</th>{heads}</tr></thead>"
        f"<tbody>{''.join(body)}</tbody></table>"
    )


def generic_html(value: Any, key: str = "") -> str:
    """Any JSON value as HTML: dicts as key/value tables (nested), lists of dicts as tables."""
    if isinstance(value, dict):
        rows = "".join(
            f"<tr><td>{esc(str(k))}</td><td>{generic_html(v, str(k))}</td></tr>"
            for k, v in value.items()
        )
        return f"<table><tbody>{rows}</tbody></table>"
    if isinstance(value, list) and value and all(isinstance(x, dict) for x in value):
        cols = list(dict.fromkeys(k for x in value for k in x))
        head = "".join(f"<th>{esc(str(c))}</th>" for c in cols)
        rows = "".join(
            "<tr>" + "".join(f"<td>{generic_html(x.get(c), c)}</td>" for c in cols) + "</tr>"
            for x in value
        )
        return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"
    return format_value(key, value)


def study_column() -> dict[str, str]:
    """The study's Table 5.2 (its three evaluation motions), per metric key, as cells."""
    return {
        k: " / ".join(f"{100 * v:.1f}" for v in vals) + " cm" for k, vals in STUDY_TABLE.items()
    }


# ---- sections -----------------------------------------------------------------------------


def verdict_html(report: Mapping[str, Any]) -> str:
    """The summary lines, each marked good (beats the baseline), bad (does not) or a warning."""
    beats = {
        c["overall"]["verdict"]: c["overall"]["beats"]
        for c in report.get("comparisons", {}).values()
        if "overall" in c
    }
    items = []
    for line in report.get("summary", []):
        cls = "warn" if line not in beats else ("good" if beats[line] else "bad")
        items.append(f'<li class="{cls}">{esc(line)}</li>')
    if not items:
        items.append('<li class="warn">No baseline was evaluated: no verdict.</li>')
    return f'<ul class="verdict">{"".join(items)}</ul>'


def _img(out: Path, rel: str) -> str:
    p = out / rel
    if not p.is_file():
        return f'<p class="note">plot {esc(rel)} is missing</p>'
    data = base64.b64encode(p.read_bytes()).decode("ascii")
    return (
        f'<figure><img alt="{esc(rel)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{esc(rel)}</figcaption></figure>"
    )


def plots_html(out: Path, rels: Sequence[str]) -> str:
    return f'<div class="plots">{"".join(_img(out, r) for r in rels)}</div>' if rels else ""


def _anchor(name: str, prefix: str = "ref-") -> str:
    """An element id for a reference or block name (any characters)."""
    return prefix + "".join(c if c.isalnum() else "-" for c in name)


def reference_section(
    name: str,
    report: Mapping[str, Any],
    out: Path,
    plots: Sequence[str],
    in_replay: bool,
    ref_key: str | None = None,
) -> str:
    """One reference's section; ``ref_key``: its entry in ``meta.references`` where that is
    named otherwise (a ``--rollout`` file names its reference's source)."""
    ctrl = report["controllers"]
    columns = {
        c: rep["per_reference"][name] for c, rep in ctrl.items() if name in rep["per_reference"]
    }
    verdicts = [
        comp["per_reference"][name]["verdict"]
        for comp in report.get("comparisons", {}).values()
        if name in comp.get("per_reference", {})
    ]
    meta = report.get("meta", {}).get("references", {}).get(ref_key or name)
    src = ""
    if meta:
        made = f", made from <code>{esc(str(meta['source']))}</code>" if meta.get("source") else ""
        src = f'<p class="meta">reference file <code>{esc(str(meta.get("path")))}</code>{made}</p>'
    button = (
        f'<button class="link" type="button" data-clip="{esc(name)}">replay it above</button>'
        if in_replay
        else ""
    )
    video = report.get("artifacts", {}).get("video", {}).get("videos", {}).get(name)
    link = f' <a href="{esc(video["path"])}">MP4 video</a> (beside this page)' if video else ""
    return (
        f'<section id="{_anchor(name)}"><h2>{esc(name)}</h2>{src}<p>{button}{link}</p>'
        + "".join(f"<p>{esc(v)}</p>" for v in verdicts)
        + metrics_table(columns, report.get("definitions", {}))
        + plots_html(out, [p for p in plots if p.startswith(f"plots/{name}/")])
        + "</section>"
    )


def settings_html(report: Mapping[str, Any]) -> str:
    defs = "".join(
        f"<dt>{esc(k)}</dt><dd>{esc(v)}</dd>" for k, v in report.get("definitions", {}).items()
    )
    return (
        '<section id="settings"><h2>Thresholds, definitions, provenance</h2>'
        + metrics_table({"value": report.get("thresholds", {})}, {}, "thresholds")
        + f'<details><summary>definitions of the metrics</summary><dl class="defs">{defs}</dl></details>'
        + f"<details><summary>provenance (meta)</summary>{generic_html(report.get('meta', {}))}</details>"
        + "</section>"
    )


_CLIP_BUTTONS = """<script>
document.addEventListener("click", (e) => {
  const b = e.target.closest("button[data-clip]");
  if (!b || !window.moimReplay) return;
  const i = window.moimReplay.data.clips.findIndex((c) => c.name === b.dataset.clip);
  if (i >= 0) { window.moimReplay.select(i, 0); document.getElementById("replay").scrollIntoView(); }
});
</script>"""


def report_body(
    report: Mapping[str, Any],
    out: Path,
    replay_clips: Sequence[str],
    replay_note: str = "",
    ref_keys: Mapping[str, str] | None = None,
) -> str:
    """The page's HTML inside ``<main>`` (the replay's markup included); ``replay_clips``:
    the references in the replay; ``ref_keys``: reference name -> its ``meta.references``
    entry, where they differ."""
    from moim.viewer.page import replay_markup

    meta = report.get("meta", {})
    ctrl = report.get("controllers", {})
    policy = report.get("policy")
    order = sorted(ctrl, key=lambda c: c != policy)  # the policy first, baselines as reported
    refs = list(dict.fromkeys(n for c in order for n in ctrl[c]["per_reference"]))
    plots = list(report.get("artifacts", {}).get("plots", []))
    runs = meta.get("runs", {})
    run = runs.get(policy, {}).get("path") if isinstance(runs.get(policy), dict) else None
    nav = [("replay", "3D replay"), ("overall", "overall metrics")]
    nav += [(_anchor(n), n) for n in refs]
    others = [k for k in report if k not in LAID_OUT]
    nav += [(_anchor(k, "block-"), k) for k in others] + [("settings", "settings")]
    parts = [
        f"<h1>Did the robot imitate the person? {esc(str(meta.get('robot', '')))}</h1>",
        '<p class="meta">'
        + f"evaluated {esc(str(meta.get('created', '')))} by moim {esc(str(meta.get('moim_version', '')))}"
        + (f"; policy <code>{esc(str(run))}</code>" if run else "")
        + (f"; <code>{esc(str(meta['command']))}</code>" if meta.get("command") else "")
        + "</p>",
        "<nav>" + "".join(f'<a href="#{a}">{esc(t)}</a>' for a, t in nav) + "</nav>",
        verdict_html(report),
        '<section id="replay"><h2>3D replay</h2>',
        '<p class="note">The robot as the controller moved it, in its MJCF colours; the '
        "reference it was asked to follow as a translucent ghost; the person's arm (thorax, "
        "shoulder, elbow, wrist, rescaled to the robot as retargeting saw it) as a skeleton "
        f"drawn over both. Robot base frame, z up, floor grid 10 cm.{esc(replay_note)}</p>",
        replay_markup() if replay_clips else '<p class="note">nothing to replay</p>',
        "</section>",
        '<section id="overall"><h2>Overall metrics</h2>',
        '<p class="note">Frame-weighted over the references; hover a metric for its definition. '
        "The study's column is its report's Table 5.2, on its own three evaluation videos "
        "(not these references).</p>",
        metrics_table(
            {c: ctrl[c]["overall"] for c in order},
            report.get("definitions", {}),
            extra={STUDY_COLUMN: study_column()},
        ),
    ]
    for c in order:  # blocks a controller carries besides its metrics
        more = {k: v for k, v in ctrl[c].items() if k not in ("per_reference", "overall")}
        if more:
            parts.append(f"<h3>{esc(c)}: more</h3>{generic_html(more)}")
    parts.append("</section>")
    keys = ref_keys or {}
    parts += [
        reference_section(n, report, out, plots, n in replay_clips, keys.get(n)) for n in refs
    ]
    rest = [p for p in plots if not any(p.startswith(f"plots/{n}/") for n in refs)]
    if rest:
        parts.append(f'<section id="training"><h2>Training</h2>{plots_html(out, rest)}</section>')
    for k in others:
        parts.append(
            f'<section id="{_anchor(k, "block-")}"><h2>{esc(k)}</h2>{generic_html(report[k], k)}</section>'
        )
    parts.append(settings_html(report))
    parts.append(_CLIP_BUTTONS)
    return "\n".join(parts)


# ---- the replay of an evaluation ----------------------------------------------------------


def source_video_of(ref: ReferenceMotion | None) -> Path | None:
    """The reference's source when it is a video file that exists (``moim extract``'s
    references name their video), else None."""
    if ref is None or not ref.source:
        return None
    p = Path(ref.source)
    return p if p.suffix.lower() in VIDEO_SUFFIXES and p.is_file() else None


def followed_reference(rollout: Rollout, refs: Mapping[str, ReferenceMotion]) -> str | None:
    """The key of the one of ``refs`` that ``rollout`` followed, where its name did not say
    (a ``--rollout`` file names its reference's source, not its file), else None."""
    from moim.motion.rollout import FOLLOW_TOLERANCE_RAD, follow_error

    errors = {n: follow_error(rollout, r) for n, r in refs.items()}
    best = min(errors, key=lambda n: errors[n], default=None)
    return best if best is not None and errors[best] <= FOLLOW_TOLERANCE_RAD else None


def evaluation_replay(
    controllers: Mapping[str, Mapping[str, Rollout]],
    refs: Mapping[str, ReferenceMotion],
    spec: RobotSpec,
    policy: str,
    source_videos: Mapping[str, Path] | None = None,
) -> tuple[dict[str, Any], dict[str, str]]:
    """The replay of an evaluation: one clip per reference, one track per controller (the
    policy first); the person where the reference is known, the source video where one was
    given or the reference names one that exists. Also: clip -> the key of ``refs`` used."""
    from moim.viewer import scene as S
    from moim.viewer.video import source_frames

    store = S.ArrayStore()
    poser = S.RobotPoser(spec)
    order = sorted(controllers, key=lambda c: c != policy)
    names = list(dict.fromkeys(n for c in order for n in controllers[c]))
    clips = []
    matched: dict[str, str] = {}
    for name in names:
        first = next(controllers[c][name] for c in order if name in controllers[c])
        key = name if name in refs else followed_reference(first, refs)
        ref = refs[key] if key is not None else None
        if key is not None:
            matched[name] = key
        tracks, times = [], {}
        for c in order:
            if name in controllers[c]:
                track, src_t = S.rollout_track(store, poser, c, controllers[c][name], ref)
                tracks.append(track)
                if src_t is not None:
                    times[c] = src_t
        video_path = (source_videos or {}).get(name) or source_video_of(ref)
        video = source_frames(video_path, times) if video_path is not None and times else None
        clips.append(S.clip_json(store, name, tracks, video))
    return S.replay_json(poser.geometry(store), clips, store), matched


def report_html(
    report: Mapping[str, Any],
    controllers: Mapping[str, Mapping[str, Rollout]],
    refs: Mapping[str, ReferenceMotion],
    spec: RobotSpec,
    out: Path,
    source_videos: Mapping[str, Path] | None = None,
) -> str:
    """The whole page for an evaluation written to ``out`` (plots are read from there)."""
    from moim.viewer.page import page_html

    policy = str(report.get("policy", "policy"))
    replay, matched = evaluation_replay(controllers, refs, spec, policy, source_videos)
    clips = [c["name"] for c in replay["clips"]]
    missing = [c["name"] for c in replay["clips"] if c["tracks"][0]["person"] is None]
    note = (
        f" No person for {', '.join(missing)}: its reference was not given (--reference) or "
        "stores no human points (the study's qpos files)."
        if missing
        else ""
    )
    title = f"moim evaluation: {report.get('meta', {}).get('robot', '')}"
    return page_html(title, report_body(report, out, clips, note, matched), replay)


def write_report_page(
    out: Path,
    report: Mapping[str, Any],
    controllers: Mapping[str, Mapping[str, Rollout]],
    refs: Mapping[str, ReferenceMotion],
    spec: RobotSpec,
    source_videos: Mapping[str, Path] | None = None,
) -> Path:
    """Write ``out/report.html`` atomically (no partial page, even when this fails)."""
    from moim.io import atomic_write

    text = report_html(report, controllers, refs, spec, out, source_videos)
    return atomic_write(out / PAGE, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def read_report(path: Path) -> dict[str, Any]:
    """An evaluation's ``metrics.json``; a missing, unreadable or foreign file is an
    :class:`InputError` naming it."""
    from moim.eval.report import FORMAT

    if not path.is_file():
        raise InputError(path, "file does not exist (not an evaluation folder?)")
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(path, f"not readable JSON ({e})") from None
    if not isinstance(report, dict) or report.get("format") != FORMAT:
        got = report.get("format") if isinstance(report, dict) else type(report).__name__
        raise InputError(path, f"is not a {FORMAT!r} file (format: {got!r})")
    return report


def page_from_folder(folder: Path) -> str:
    """The report page of an evaluation folder that has none (an older moim wrote it), from
    its ``metrics.json``, ``rollouts/`` and the reference files ``metrics.json`` names."""
    from moim.paths import REPO_ROOT
    from moim.robots import get_robot
    from moim.sources.study_reference import load_any_reference

    report = read_report(folder / "metrics.json")
    meta = report.get("meta", {})
    controllers: dict[str, dict[str, Rollout]] = {}
    for c, rep in report.get("controllers", {}).items():
        for name in rep.get("per_reference", {}):
            p = folder / "rollouts" / c / f"{name}.npz"
            if p.is_file():
                controllers.setdefault(c, {})[name] = Rollout.load(p)
    if not controllers:
        raise InputError(
            folder / "rollouts",
            "no rollouts to replay (evaluations of --rollout files keep them where they were); "
            "evaluate again to write report.html",
        )
    spec = get_robot(str(meta.get("robot", "iiwa14")))
    refs = {}
    for name, r in meta.get("references", {}).items():
        p = Path(str(r.get("path", "")))
        if not p.is_file() and not p.is_absolute():  # relative to where eval ran: try the repo
            p = REPO_ROOT / p
        if p.is_file():
            refs[name] = load_any_reference(p, spec.name)
    return report_html(report, controllers, refs, spec, folder)
