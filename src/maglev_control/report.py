"""The reproduction report: Table 2 side by side, figures, interpretations (md + html)."""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

__all__ = ["table2_markdown", "tuned_markdown", "write_report", "summary_table",
           "fmt_value", "fmt_or_na", "caption"]

_MARK = {"yes": "✔", "partly": "≈", "no": "✘", "n/a": "–"}


def fmt_or_na(x: float | None, fmt: str = ".3g") -> str:
    """A number for a line of text; "n/a" where there is none.

    Parameters
    ----------
    x : float or None
        The value. None or a non-finite value (a run that left nothing to measure)
        gives ``"n/a"``.
    fmt : str, default ".3g"
        The format spec of a number (``format(x, fmt)``).

    Returns
    -------
    str
        The formatted number, or ``"n/a"``.
    """
    return "n/a" if x is None or not math.isfinite(x) else format(x, fmt)


def fmt_value(x: Any, nd: int = 3, unit: str = "") -> str:
    """A number for a table: 3 significant digits, "not settled" for inf, "—" for None.

    Parameters
    ----------
    x : float, int, bool or None
        The value. None gives ``"—"``; a boolean ``"yes"`` / ``"none"``; a non-finite
        float (inf, NaN) ``"not settled"``.
    nd : int, default 3
        Significant digits (``g`` format).
    unit : str, default ""
        Appended to a number as given (include the leading space, e.g. ``" mm"``).

    Returns
    -------
    str
        The formatted cell.

    Examples
    --------
    >>> fmt_value(0.24813, 3, " mm")
    '0.248 mm'
    >>> fmt_value(float("inf"), 3, " s")
    'not settled'
    >>> fmt_value(None)
    '—'
    """
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "none"
    if isinstance(x, float) and not math.isfinite(x):
        return "not settled"
    return f"{x:.{nd}g}{unit}"


_v = fmt_value


def _case_rows(rows: list, case: str) -> list:
    return [r for r in rows if r.case == case]


def _settle(r) -> str:
    """The settling cell: the compared convention first, the other in brackets."""
    tgt, fin = _v(r.time_s, 3, " s"), _v(r.time_final_s, 3, " s")
    if getattr(r, "time_convention", "target") == "final":
        return f"{fin} *(final value)* [about target: {tgt}]"
    return f"{tgt} [final value: {fin}]"


def _settle_short(r) -> str:
    if getattr(r, "time_convention", "target") == "final":
        return _v(r.time_final_s, 3, " s") + "*"
    return _v(r.time_s, 3, " s")


def _tuned_settle(t: dict | None) -> str:
    return "" if t is None else f"{_v(t['time_s'], 3, ' s')} / "


def _tuned_cell(t: dict | None, key: str, nd: int = 3, unit: str = "") -> str:
    return "" if t is None else f"{_v(t[key], nd, unit)} / "


def table2_markdown(rows: list, figures: dict[str, list[str]] | None = None) -> str:
    """Table 2, reproduced (ours | tuned | paper | verdict per cell), one table per case.

    The tuned value (our design: the controller tuned to the paper's specification by
    ``maglev tune``) appears where the row has one; the verdicts compare ours with the
    paper only.

    Parameters
    ----------
    rows : list of Table2Row
        The rows (:class:`maglev_control.reproduce.Table2Row`), grouped by case in the
        order they first appear.
    figures : dict of str to list of str, optional
        Case -> Markdown image lines to put under that case's table.

    Returns
    -------
    str
        The Markdown tables with their legend, ending in a newline.
    """
    out = []
    tuned = any(getattr(r, "tuned", None) for r in rows)
    col = "ours / tuned / paper" if tuned else "ours / paper"
    for case in dict.fromkeys(r.case for r in rows):
        rs = _case_rows(rows, case)
        role = rs[0].role
        out.append(f"### {case}" + (" (documented variant, compared with the paper's Case 2)"
                                    if role == "variant" else ""))
        out.append("")
        if rs[0].is_case1:
            out.append(f"| controller | status | settling time: {col} | error: {col} "
                       f"| overshoot: {col} | chattering: {col} | verdict |")
            out.append("|---|---|---|---|---|---|---|")
            for r in rs:
                t = getattr(r, "tuned", None)
                out.append(
                    f"| {r.controller} | {r.status} | {_settle(r)} / {_tuned_settle(t)}"
                    f"{r.paper_time_s} {_MARK[r.v_time]} | {_v(r.error_mm, 3, ' mm')} / "
                    f"{_tuned_cell(t, 'error_mm', 3, ' mm')}"
                    f"{r.paper_error_mm} {_MARK[r.v_error]} | "
                    f"{_v(r.overshoot_percent, 3, ' %')} / "
                    f"{_tuned_cell(t, 'overshoot_percent', 3, ' %')}"
                    f"{r.paper_overshoot_percent} {_MARK[r.v_overshoot]} | {_v(r.chattering)} "
                    f"({r.chattering_hf_rms_A:.2g} A) / {_tuned_cell(t, 'chattering')}"
                    f"{r.paper_chattering} {_MARK[r.v_chattering]} | **{r.verdict}** |")
        else:
            out.append(f"| controller | status | settling time: {col} | max error: {col} "
                       f"| air-gap fluctuation: {col} | chattering: {col} | verdict |")
            out.append("|---|---|---|---|---|---|---|")
            for r in rs:
                t = getattr(r, "tuned", None)
                status = r.status + (f" at {r.lost_at_s:.3g} s" if r.lost_at_s else "")
                out.append(
                    f"| {r.controller} | {status} | {_settle(r)} / {_tuned_settle(t)}"
                    f"{r.paper_time_s} {_MARK[r.v_time]} | "
                    f"{_v(r.max_error_mm, 3, ' mm')} / {_tuned_cell(t, 'max_error_mm', 3, ' mm')}"
                    f"{r.paper_max_error_mm} {_MARK[r.v_max_error]} | "
                    f"{_v(r.fluctuation_percent, 3, ' %')} / "
                    f"{_tuned_cell(t, 'fluctuation_percent', 3, ' %')}"
                    f"{r.paper_fluctuation_percent} {_MARK[r.v_fluctuation]} | "
                    f"{_v(r.chattering)} ({r.chattering_hf_rms_A:.2g} A) / "
                    f"{_tuned_cell(t, 'chattering')}"
                    f"{r.paper_chattering} {_MARK[r.v_chattering]} | **{r.verdict}** |")
        out.append("")
        for line in (figures or {}).get(case, []):
            out += [line, ""]
    if tuned:
        out.append("*tuned*: the same controller with gains tuned to the paper's specification "
                   "by `maglev tune table2-<controller>` — **our design, not a reproduction**; "
                   "the verdicts compare our runs with the paper's gains against the paper only "
                   "(see \"Tuned to the paper's specification\" below).")
    out.append("")
    out.append("Settling time: the 2 % band about the target, unless marked *(final value)*: "
               "there the paper's pair (a finite settling time beside a steady-state error "
               "larger than the band) is only possible about the final value "
               "(python-control's `step_info` convention), and that one is compared; the "
               "other convention follows in brackets.")
    out.append("")
    out.append("✔ reproduced (within 20 %, or the bound holds), ≈ partly (within 50 %, or "
               "within twice the bound), ✘ not reproduced, – not applicable. 'Proposed method' "
               "rows compare both `arc` and `arc-paper` with the paper's column.")
    return "\n".join(out) + "\n"


def summary_table(study) -> str:
    """A compact text table for the terminal.

    Parameters
    ----------
    study : StudyResult
        The study (:class:`maglev_control.reproduce.StudyResult`): its ``table`` and
        ``metrics``.

    Returns
    -------
    str
        One header line and one line per Table 2 row (settling time [s], overshoot [%],
        error [mm], chattering, verdict).
    """
    lines = [f"{'case':15s} {'controller':10s} {'status':13s} {'settling':>11s} "
             f"{'overshoot':>9s} {'error':>10s} {'chatter':>7s}  verdict   (settling: about "
             f"the target; * about the final value, the convention the paper's pair needs)"]
    for r in study.table:
        err = r.error_mm if r.is_case1 else r.max_error_mm
        ovs = study.metrics[(r.case, r.controller)]["overshoot_percent"]
        lines.append(f"{r.case:15s} {r.controller:10s} {r.status:13s} "
                     f"{_settle_short(r):>11s} "
                     f"{_v(ovs, 3):>8s}%"
                     f" {_v(err, 3, ' mm'):>10s} {_v(r.chattering):>7s}  {r.verdict}")
    return "\n".join(lines)


def _claims(study) -> list[str]:
    """Sentences naming what did and did not reproduce, with the numbers."""
    out = []
    for r in study.table:
        if r.role != "paper":
            continue
        what = "reproduced" if r.verdict == "reproduced" else (
            "partly reproduced" if r.verdict == "partly" else "NOT reproduced")
        bits = [f"settling {_settle(r)} vs {r.paper_time_s}"]
        if r.is_case1:
            bits += [f"error {_v(r.error_mm, 3, ' mm')} vs {r.paper_error_mm}",
                     f"overshoot {_v(r.overshoot_percent, 3, ' %')} vs "
                     f"{r.paper_overshoot_percent}"]
        else:
            bits += [f"max error {_v(r.max_error_mm, 3, ' mm')} vs {r.paper_max_error_mm}",
                     f"fluctuation {_v(r.fluctuation_percent, 3, ' %')} vs "
                     f"{r.paper_fluctuation_percent}"]
        bits.append(f"chattering {_v(r.chattering)} vs {r.paper_chattering}")
        extra = f" (status {r.status})" if r.status != "completed" else ""
        out.append(f"{r.case} / {r.controller}: {what}{extra} — " + "; ".join(bits) + ".")
    return out


def _sweep_text(sw) -> list[str]:
    out = []
    for c, d in (sw.critical_delay_s if sw is not None else {}).items():
        rows = sw.delay[c]
        ok = [p.x for p in rows if not p.lost]
        if d is None:
            out.append(f"{c}: kept levitation up to the largest constant delay tried "
                       f"({max(ok) * 1e3:g} ms).")
        else:
            last_ok = max((x for x in ok if x < d), default=0.0)
            out.append(f"{c}: levitation held at {last_ok * 1e3:g} ms and was lost at "
                       f"{d * 1e3:g} ms of constant measurement delay.")
    return out


def _bench_text(bench) -> list[str]:
    """The report's bench section: PID and ARC in real time, and their offline replay."""
    if not bench:
        return []
    st = bench.settings
    md = ["## Bench: the hardware test, in software", "",
          f"Section 6 of the paper runs the controllers on a dSPACE rig with uncertain delay; "
          f"PID became unstable after about 14 s, the proposed controller held the gap. Here "
          f"each controller ran for {bench.duration_s:g} s of wall clock as a real-time node "
          f"at {st['rate_Hz']:g} Hz against the plant emulator (chopper current loop, 1 ms), "
          f"over python-can's `{st['interface']}` bus with the DBC frames; the delay is the "
          f"real message path plus, on purpose (the paper gives no values: our choice), a "
          f"uniform {st['extra_delay_s'] * 1e3:g}-{st['extra_delay_max_s'] * 1e3:g} ms extra "
          f"sensor delay and the arbitration delay of a CAN bus at {st['bus_load']:g} load. "
          "Each run's recorded latency trace was replayed by the offline engine.", "",
          "| controller | bench status | settling | ss error | loop latency median / p99 / max "
          "| tick jitter p99 | missed | offline replay: gap RMS diff (after 1 s) | max diff |",
          "|---|---|---|---|---|---|---|---|---|"]
    for ctrl, row in bench.runs.items():
        s, c, m, t = row.summary, row.compare, row.metrics, row.timing
        ll = t.get("loop_latency", {})
        md.append(
            f"| {ctrl} | {s['status']} ({s['t_end_s']:.2f} s) | "
            f"{fmt_value(m.get('settling_time_s'), 3, ' s')} | "
            f"{fmt_value(_scale(m.get('steady_state_error_m'), 1e3), 3, ' mm')} | "
            f"{fmt_value(_scale(ll.get('median'), 1e3), 3)} / "
            f"{fmt_value(_scale(ll.get('p99'), 1e3), 3)} / "
            f"{fmt_value(_scale(ll.get('max'), 1e3), 3)} ms | "
            f"{fmt_value(s.get('jitter_p99_us'), 3, ' µs')} | {s.get('missed_deadlines')} | "
            f"{fmt_value(c.get('gap_rms_diff_um'), 3, ' µm')} "
            f"({fmt_value(c.get('gap_rms_diff_after_settle_um'), 3, ' µm')}) | "
            f"{fmt_value(c.get('gap_max_diff_pct_of_lift'), 2, ' % of lift')} |")
    runs = bench.runs

    def summ(ctrl):
        return runs[ctrl].summary if ctrl in runs else {}

    pid_ok = summ("pid").get("status") == "completed"
    arc_ok = summ("arc").get("status") == "completed"
    pid_end = summ("pid").get("t_end_s")
    claim = (f"**reproduced in kind**: PID lost the gap (at {pid_end:.2f} s here, the paper: "
             f"after about 14 s), ARC held it" if (not pid_ok and arc_ok) else
             "**not reproduced** on this bench: " + ("both held the gap" if pid_ok and arc_ok
                                                     else "PID held, ARC did not" if pid_ok
                                                     else "neither held the gap"))
    if any(r.summary.get("warnings") for r in runs.values()):
        claim += (" (but the bench's own records say that a run's outcome may be this "
                  "machine's load, not the controller's: see the stalls below)")
    md += ["", f"The paper's hardware claim (PID unstable after about 14 s, the proposed "
           f"controller stable): {claim}, with these settings and this machine's delays. "
           "The replay keeps each tick's sensor-to-actuation latency and puts the ticks on the "
           "nominal grid; what remains of the difference is the tick-instant jitter.", ""]
    warn = [f"- {ctrl}: {w}" for ctrl, row in runs.items()
            for w in row.summary.get("warnings") or []]
    if warn:
        md += ["Node stalls the bench measured shortly before a run ended:", "", *warn, ""]
    return md


def _scale(v, k: float):
    return None if v is None else k * v


def tuned_markdown(study) -> list[str]:
    """The section on the controllers tuned to the paper's specification (our design).

    Parameters
    ----------
    study : StudyResult
        The study (:class:`maglev_control.reproduce.StudyResult`): its ``tuning``
        summaries and ``tuned`` runs.

    Returns
    -------
    list of str
        Markdown lines of the section; empty when the study has no tuning.
    """
    tuning = getattr(study, "tuning", None) or {}
    if not tuning:
        return []
    md = ["## Tuned to the paper's specification (our design, not a reproduction)", "",
          "Table 2 taken as a requirement: settling <= 0.82 s (Case 1) and <= 0.91 s (Case 2; "
          "2 % band about the target), overshoot <= 1 %, steady-state error <= 0.01 mm, no "
          "chattering, no loss of levitation, over case1, case2, case2-scaled and "
          "case2-boarding with the bus load drawn in 0.3 .. 0.9 and the mass -10 % .. +30 % "
          "(`src/maglev_control/specs/table2-<controller>.toml`; the boarding case requires "
          "the error back under 0.01 mm within 1 s of the step). Gains from `maglev tune "
          "table2-<controller>` (CMA-ES over the batch engine), checked on fresh draws never "
          "used in tuning. The rows: the paper's own cases (nominal mass, bus load 0.6).", "",
          "| controller | tuned gains | held-out runs missing a requirement (95 % interval) "
          "| exact delay margin | " + " | ".join(
              c for c in dict.fromkeys(k[0] for k in study.tuned)) + " |",
          "|---|---|---|---|" + "---|" * len({k[0] for k in study.tuned})]
    for ctrl, t in tuning.items():
        gains = ", ".join(f"{k} = {v:.4g}" for k, v in t["tuned"].items())
        ho = t.get("held_out") or {}
        if ho:
            lo, hi = ho["interval95"]
            hos = (f"{ho['failures']} of {ho['runs']} ({ho['failure_rate'] * 100:.1f} %, "
                   f"{lo * 100:.1f} .. {hi * 100:.1f} %)")
        else:
            hos = "not checked"
        dm = t["best"].get("delay_margin_s")
        dms = _v(dm * 1e3, 3, " ms") if isinstance(dm, (int, float)) else "—"
        cells = []
        for case in dict.fromkeys(k[0] for k in study.tuned):
            r = study.tuned.get((case, ctrl))
            if r is None:
                cells.append("—")
                continue
            ok = "✔ holds" if r.held else "✘ " + ", ".join(r.not_held)
            cells.append(f"{r.status}, settling {_v(r.time_s, 3, ' s')}, overshoot "
                         f"{_v(r.overshoot_percent, 2, ' %')}, error "
                         f"{_v(r.error_mm, 2, ' mm')}: {ok}")
        md.append(f"| {ctrl} | {gains} | {hos} | {dms} | " + " | ".join(cells) + " |")
    rates = {c: t["held_out"]["failure_rate"] for c, t in tuning.items() if t.get("held_out")}
    if rates:
        best = min(rates, key=rates.get)
        need = max((t.get("min_delay_margin_s") or 0.0) for t in tuning.values())
        short = [c for c, t in tuning.items()
                 if isinstance(t["best"].get("delay_margin_s"), (int, float))
                 and t["best"]["delay_margin_s"] < (t.get("min_delay_margin_s") or 0.0)]
        if rates[best] == 0:
            text = (f"**What tuning achieves**: {best} holds every requirement in every "
                    f"held-out run.")
        else:
            text = (f"**What tuning achieves**: no tuned controller holds every requirement "
                    f"in every held-out run — the specification is not met. The closest is "
                    f"{best} ({rates[best] * 100:.1f} % of its held-out runs miss a "
                    f"requirement).")
        md += ["", text]
        if short:
            md[-1] += (f" Below the required {need * 1e3:g} ms delay margin: "
                       f"{', '.join(short)} (the tuner traded margin for the other "
                       f"requirements; the bench run, with its own delays, shows what that "
                       f"costs).")
    md += [""]
    return md


def caption(name: str, titles: dict[str, str] | None = None) -> str:
    """A figure's caption from its file name (the study's naming scheme).

    Parameters
    ----------
    name : str
        The figure's file name or path (e.g. ``overlay_case1.png``,
        ``fig_case2_arc.png``, ``sweep_delay.png``).
    titles : dict of str to str, optional
        Case -> scenario title, used in place of the case name.

    Returns
    -------
    str
        The caption; for a name outside the scheme, the stem with ``_`` as spaces.
    """
    titles = titles or {}
    stem = Path(name).stem
    parts = stem.split("_")
    what = {"sweep_bus_load": "settling time and steady-state error against the CAN bus "
                              "load (Case 1)",
            "sweep_delay": "settling time and steady-state error against a constant "
                           "measurement delay (Case 1), until levitation is lost",
            "noise_chattering": "chattering (current RMS above 200 Hz) against the gap-sensor "
                                "noise"}
    if stem in what:
        return what[stem].capitalize()
    if parts[0] == "overlay" and len(parts) >= 2:
        case = parts[1]
        head = titles.get(case, case)
        if stem.endswith("_tuned"):
            return (f"{head}: the controllers tuned to the paper's specification (our design), "
                    f"air gap, velocity and current")
        return f"{head}: every controller with the paper's gains, air gap, velocity and current"
    if parts[0] == "fig" and len(parts) >= 2 and parts[1] == "bench":
        return (f"Real-time bench, {'_'.join(parts[2:])}: the run (solid) and its offline "
                f"replay with the recorded latencies (dotted)")
    if parts[0] == "fig" and len(parts) >= 3:
        case, ctrl = parts[1], "_".join(parts[2:])
        tuned = " (tuned to the paper's specification: our design)" \
            if ctrl.endswith("-tuned") else ""
        return (f"{titles.get(case, case)} — {ctrl.removesuffix('-tuned')}{tuned}: air gap "
                f"(reference dashed), gap velocity, coil current")
    return stem.replace("_", " ")


def _fig(p: Path, titles: dict[str, str]) -> str:
    return f"![{caption(p.name, titles)}]({p.name})"


def write_report(study, scenarios: dict, interpretations: list) -> list[Path]:
    """Write report.md and the self-contained report.html; return their paths.

    Each figure sits in the section it belongs to, with a caption; the HTML embeds the
    figures (base64).

    Parameters
    ----------
    study : StudyResult
        The study (:class:`maglev_control.reproduce.StudyResult`); the report goes to
        ``study.out`` and shows the PNG files of ``study.files``.
    scenarios : dict of str to Scenario
        Case name -> its :class:`~maglev_control.scenario.Scenario` (titles,
        descriptions, seeds, A2 draws).
    interpretations : list of tuple of str
        ``(what, chosen, why)`` rows of the interpretations table.

    Returns
    -------
    list of pathlib.Path
        The paths of ``report.md`` and ``report.html``.
    """
    out: Path = study.out
    figs = [p for p in study.files if p.suffix == ".png"]
    titles = {name: sc.title for name, sc in scenarios.items()}
    placed: set[str] = set()

    def take(pred) -> list[str]:
        got = [p for p in figs if p.name not in placed and pred(p.name)]
        placed.update(p.name for p in got)
        return [_fig(p, titles) for p in got]

    md = ["# Reproduction of Sun, Xie, Xu & Lin (2020), Section 5", ""]
    if getattr(study, "quick", False):
        md += ["> **Quick run** (`--quick`: 1.5 s runs, short sweeps and bench runs, for tests "
               "and a first look). The numbers below are **not** the study's: run `maglev "
               "reproduce` without `--quick` for those.", ""]
    md += ["Every number in our columns is a metric of a simulation made by this run "
           f"(maglev-control, {study.wall_s:.0f} s of wall time); the paper's column is copied "
           "from its Table 2. Where the paper is silent or inconsistent an interpretation was "
           "made; each is listed below with its reason and is a named option in the code.", "",
           "## Verdicts on the paper's claims", ""]
    md += [f"- {s}" for s in _claims(study)]
    case_figs = {case: take(lambda n, c=case: n in (f"overlay_{c}.png",
                                                    f"overlay_{c}_tuned.png"))
                 for case in dict.fromkeys(r.case for r in study.table)}
    md += ["", "## Table 2, reproduced", "", table2_markdown(study.table, case_figs)]
    md += tuned_markdown(study)
    md += ["## Scenarios", ""]
    for name, sc in scenarios.items():
        a2 = sc.describe()["a2_draw"]
        a2s = (f" A2 draw: randi(10) = {a2['randi10']}, randi(20) = {a2['randi20']}, "
               f"A2 = {a2['A2']}." if a2 else "")
        md.append(f"- **{name}** — {sc.title}. {' '.join(sc.description.split())}{a2s} "
                  f"Seed {sc.seed}.")
    md += ["", "## Interpretations", "", "| what | chosen | why |", "|---|---|---|"]
    md += [f"| {a} | {b} | {c} |" for a, b, c in interpretations]
    sw = study.sweeps
    md += ["", "## Beyond the paper", "",
           f"Delay sweeps on Case 1 ({sw.duration_s if sw else 0:g} s runs): each controller's "
           "settling time and steady-state error as the CAN bus load rises (from 0.25: the 1 ms "
           "gap-sensor frame alone loads the 500 kbit/s bus to 0.23), and as a constant "
           "measurement delay rises until levitation is lost. `arc-paper` is left out of the "
           "sweeps: it does not lift off its skids within a run of this length.", ""]
    md += [f"- {s}" for s in _sweep_text(sw)]
    md += [""]
    for line in take(lambda n: n in ("sweep_bus_load.png", "sweep_delay.png")):
        md += [line, ""]
    md += ["Sensor noise: the chattering figure (current RMS above 200 Hz) against the "
           "gap-sensor noise.", ""]
    for line in take(lambda n: n == "noise_chattering.png"):
        md += [line, ""]
    bench_md = _bench_text(getattr(study, "bench", None))
    md += bench_md
    if bench_md:
        for line in take(lambda n: n.startswith("fig_bench_")):
            md += [line, ""]
    rest = take(lambda n: True)
    if rest:
        md += ["## Every run", "", "Each run of Table 2 on its own (the cases' overlays are "
               "under their tables).", ""]
        for line in rest:
            md += [line, ""]
    mdp = out / "report.md"
    mdp.write_text("\n".join(md))
    hp = out / "report.html"
    hp.write_text(_html("\n".join(md), figs))
    return [mdp, hp]


def _inline(text: str) -> str:
    import re

    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
    t = re.sub(r"`(.+?)`", r"<code>\1</code>", t)
    return t


def _html(md: str, figs: list[Path], title: str = "reproduction") -> str:
    """A minimal Markdown-to-HTML for our own report, figures embedded as base64."""
    data = {p.name: base64.b64encode(p.read_bytes()).decode() for p in figs}
    body, table, in_list = [], [], False
    toc: list[tuple[int, str, str]] = []
    ids: set[str] = set()
    for line in md.split("\n") + [""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if all(set(c) <= {"-"} for c in cells):
                continue
            table.append(cells)
            continue
        if table:
            head, *rows = table
            body.append("<table><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head)
                        + "</tr>" + "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>"
                                                             for c in r) + "</tr>"
                                            for r in rows) + "</table>")
            table = []
        if line.startswith("- "):
            if not in_list:
                body.append("<ul>")
                in_list = True
            body.append(f"<li>{_inline(line[2:])}</li>")
            continue
        if in_list:
            body.append("</ul>")
            in_list = False
        if line.startswith("!["):
            cap = line[2:line.index("](")]
            name = line[line.index("](") + 2:-1]
            body.append(f'<figure><img alt="{html.escape(cap)}" '
                        f'src="data:image/png;base64,{data[name]}"><figcaption>'
                        f"{_inline(cap)} <small>({html.escape(name)})</small></figcaption>"
                        f"</figure>")
        elif line.startswith("### ") or line.startswith("## "):
            level = 3 if line.startswith("### ") else 2
            text = line[level + 1:]
            ident = _slug(text, ids)
            toc.append((level, ident, text))
            body.append(f'<h{level} id="{ident}">{_inline(text)}</h{level}>')
        elif line.startswith("> "):
            body.append(f'<p class="note">{_inline(line[2:])}</p>')
        elif line.startswith("# "):
            body.append(f"<h1>{_inline(line[2:])}</h1>")
        elif line.strip():
            body.append(f"<p>{_inline(line)}</p>")
    css = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;"
           "line-height:1.4}table{border-collapse:collapse;margin:1em 0;font-size:0.9em;"
           "display:block;overflow-x:auto}td,th{border:1px solid #bbb;padding:3px 6px}"
           "th{background:#eee}img{max-width:100%}figure{margin:1em 0}"
           "figcaption{font-size:0.9em;color:#333}code{background:#f4f4f4}"
           "nav{background:#f7f7f7;padding:0.5em 1em;margin:1em 0}nav ul{margin:0.2em 0}"
           ".note{background:#fff3cd;border-left:4px solid #e0a800;padding:0.5em 1em}")
    if toc:
        items, depth = [], 2
        for level, ident, text in toc:
            if level > depth:
                items.append("<ul>")
            elif level < depth:
                items.append("</ul>")
            depth = level
            items.append(f'<li><a href="#{ident}">{_inline(text)}</a></li>')
        if depth > 2:
            items.append("</ul>")
        nav = "<nav><b>Contents</b><ul>" + "".join(items) + "</ul></nav>"
        first = next((i for i, b in enumerate(body) if b.startswith("<h1>")), -1)
        body.insert(first + 1, nav)
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>maglev-control {html.escape(title)}</title><style>{css}</style></head>"
            "<body>" + "\n".join(body) + "</body></html>")


def _slug(text: str, seen: set[str]) -> str:
    """A unique HTML id for a heading."""
    import re

    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
    ident, k = base, 1
    while ident in seen:
        k += 1
        ident = f"{base}-{k}"
    seen.add(ident)
    return ident


def write_guideway_report(out: Path, rep: dict, figs: list[Path]) -> list[Path]:
    """``report.md`` and the self-contained ``report.html`` of ``maglev guideway``: stable
    on the rig, unstable on the girder."""
    c, eq = rep["case"], rep["equilibrium"]
    rows = rep.get("eigenvalues", [])
    flips = [r["k_I_V_A"] for r in rows
             if r["rigid_dominant"][0] < 0.0 < r["flexible_dominant"][0]]
    run = rep.get("run")
    run_flips = bool(run and run["growth_1_s"] > 0.0 and run["rigid_status"] == "completed")
    heading = ("Stable on the rig, unstable on the girder" if flips or run_flips else
               f"Guideway scenario {rep['scenario']['name']}" if set(rep) & {
                   "eigenvalues", "run", "ride", "delay_margins"} == set() and "scenario" in rep
               else "Rigid guideway against the girder")
    def pts(v, fmt):
        return (format(v[0], fmt) if max(v) - min(v) <= 1e-12 * max(1.0, abs(v[0])) else
                "[" + ", ".join(format(x, fmt) for x in v) + "]")

    md = [f"# {heading}", "",
          f"The {c['model'].replace(' on a girder', '').replace(' on a rigid guideway', '')} "
          f"on a {c['span_m']:g} m simply supported girder "
          f"(first mode {c['girder_f1_Hz']:.4g} Hz, {c['n_modes']} mode(s)), each magnet "
          f"under the current law i_ref = i0 + k_p (delta - delta0) + k_d v (k_p = "
          f"{c['k_p_A_m']:g} A/m, k_d = {c['k_d_As_m']:g} A s/m on the {c['velocity']} "
          "velocity) with the chopper as a proportional current loop of gain k_I. "
          f"Source of the numbers: {c['source']}.", "",
          f"Loaded equilibrium: {pts(eq['load_N'], '.4f')} N and "
          f"{pts(eq['current_A'], '.5f')} A per point; the girder deflects "
          f"{pts(eq['deflection_mm'], '.6f')} mm under the magnets ({c['n_modes']} modes; "
          f"the exact beam: {pts(eq['deflection_exact_mm'], '.6f')} mm, truncation "
          f"{pts(eq['truncation_um'], '+.3f')} µm).", "",
          "Interpretations: " + "; ".join(f"{k}: {v}" for k, v in rep["interpretation"].items())
          + ".", ""]
    if "eigenvalues" in rep:
        md += ["## Rigid guideway against the girder (linear, no delay)", "",
               "| k_I [V/A] | rigid growth [1/s] | rigid freq [Hz] | girder growth [1/s] | "
               "girder freq [Hz] | girder |", "|---|---|---|---|---|---|"]
        for r in rep["eigenvalues"]:
            a, b = r["rigid_dominant"], r["flexible_dominant"]
            md.append(f"| {r['k_I_V_A']:g} | {a[0]:+.6f} | {a[1]:.4f} | {b[0]:+.6f} | "
                      f"{b[1]:.4f} | {b[2]} |")
        if flips:
            md += ["", "Stable on a rigid guideway and self-excited on the girder at k_I = "
                   + ", ".join(f"{k:g}" for k in flips) + " V/A."]
        md += ["", f"Critical current-loop gain on this girder: "
               f"{rep['critical_k_I_V_A']:.4f} V/A (self-excited below it).", ""]
    if "delay_margins" in rep:
        md += ["## The delay margin a rigid rig promises, and what the girder leaves", "",
               "Exact (no Pade), the same delay on every point's measurement.", "",
               "| k_I [V/A] | rigid [ms] | at [Hz] | girder [ms] | at [Hz] | left |",
               "|---|---|---|---|---|---|"]
        for r in rep["delay_margins"]:
            left = r["flexible_ms"] / r["rigid_ms"] if r["rigid_ms"] > 0 else 0.0
            md.append(f"| {r['k_I_V_A']:g} | {r['rigid_ms']:.4f} | {r['rigid_Hz']:.3f} | "
                      f"{r['flexible_ms']:.4f} | {r['flexible_Hz']:.3f} | {100 * left:.0f} % |")
        md.append("")
    if "critical_k_I_vs_f1" in rep:
        d = rep["critical_k_I_vs_f1"]
        md += ["## Critical k_I over the girder's first frequency", "",
               ", ".join(f"{f:g} Hz: {k:.2f} V/A" for f, k in zip(d["f1_Hz"], d["k_I_V_A"],
                                                                   strict=True)), ""]
    if "stability_maps" in rep:
        md += ["## How stability is lost", "",
               "Dominant root over two parameters (linear, the figure stability_maps.png); "
               "Hopf: a complex pair crosses (self-excited oscillation), divergent: a real "
               "root (the magnet pulls onto the rail or drops).", "",
               "| map | points | unstable | Hopf | divergent | Hopf frequencies [Hz] |",
               "|---|---|---|---|---|---|"]
        for m in rep["stability_maps"]:
            f = m["hopf_frequency_Hz"]
            md.append(f"| {m['y']} x {m['x']} | {m['points']} | {m['unstable']} | "
                      f"{m['hopf']} | {m['divergent']} | "
                      f"{'-' if f is None else f'{f[0]:.1f}..{f[1]:.1f}'} |")
        md.append("")
    if "run" in rep:
        r = rep["run"]
        md += ["## A nonlinear run in the compiled engine", "", r["text"], ""]
    if "scenario" in rep:
        r = rep["scenario"]
        md += [f"## Scenario {r['name']}", "", r["title"] + ".", "", r["text"] + ".",
               "", f"File: {r['file']}.", ""]
    if "ride" in rep:
        r = rep["ride"]
        md += [f"## Ride at {r['speed_m_s']:g} m/s over {r['spans']} span(s)", "",
               f"k_I = {r['k_I_V_A']:g} V/A, {r['law']}, {r['delay']}; "
               f"track: {r['profile']}.", "",
               "| guideway | status | Sperling Wz | ISO 2631 a_w [m/s^2] | FRA 1994 | "
               "gaps [mm] |", "|---|---|---|---|---|---|"]
        for name in ("girder", "rigid"):
            x = r[name]
            md.append(f"| {name} | {x['status']} | {x['sperling_wz']:.3f} | "
                      f"{x['iso2631_aw_m_s2']:.4g} | {'held' if x['fra_holds'] else 'not held'} "
                      f"(+{x['fra_peak_up_g']:.3g} g / -{x['fra_peak_down_g']:.3g} g) | "
                      f"{x['gap_range_mm'][0]:.3f}..{x['gap_range_mm'][1]:.3f} |")
        md.append("")
    if "fryba" in rep:
        r = rep["fryba"]
        md += ["## The girder alone under a moving force (Fryba)", "",
               "| alpha | engine | closed form |", "|---|---|---|"]
        md += [f"| {a:g} | {d:.5f} | {c:.5f} |" for a, d, c in zip(
            r["alpha"], r["daf_engine"], r["daf_closed_form"], strict=True)]
        md.append("")
    md += ["## Figures", ""]
    for p in figs:
        md += [f"![{p.stem}]({p.name})", ""]
    mdp = out / "report.md"
    mdp.write_text("\n".join(md))
    hp = out / "report.html"
    hp.write_text(_html("\n".join(md), figs, title="guideway study"))
    return [mdp, hp]
