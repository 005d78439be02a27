"""The paper's claims, scored from a reproduction's ``summary.json`` (Krieg & Mohseni 2010).

Every row quotes the paper's sentence and where it stands; the procedure each criterion is derived
by, and why a criterion changed, are in docs/reproduction.md ("How each row of the scoreboard is
derived").  A criterion is a list of :class:`Test` (one comparison each, with its threshold): the
verdict is that they all hold, the margin is the binding one's.  Closed-loop rows are scored under
each convention present in the summary ((A) ``closed_loop``, (B) ``closed_loop_trim``,
(C) ``closed_loop_force``).

More: docs/internals.md, section ``vrtcosim.experiments.claims``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

from vrtcosim.experiments import claims_rows
from vrtcosim.experiments.claims_rows import (  # noqa: F401 - re-exported: claims is the scoreboard's one module
    ADEQUATE_CORRELATION,
    BEYOND_CAPACITY_FRACTION,
    CLAIMS,
    CONVENTIONS,
    CUTOFF_REL_TOL,
    GAIN_TOL_DB,
    KINDS,
    MARK_BEGIN,
    MARK_END,
    NEAR_F_MAX,
    NEARLY_IDENTICAL_RATIO,
    REGIMES,
    SETTLING_REL_TOL,
    TAU_REL_TOL,
    THIN_DB,
    THIN_SHARE,
    VERDICTS,
    WITHIN_CAPACITY_FRACTION,
    Claim,
    Criterion,
    MissingResult,
    Test,
    above,
    at_most,
    db_off_by_more,
    db_within,
    exceeds,
    get,
    ratio_at_most,
    within,
)
from vrtcosim.files import OutputError, check_output, make_folder, read_text, write_text

# --------------------------------------------------------------------------- evaluation


def _margin(tests: Sequence[Test]) -> Optional[Dict[str, Any]]:
    """The binding test's margin (the smallest): what, value, unit, thin."""
    if not tests:
        return None
    t = min(tests, key=lambda x: x.margin / x.thin if x.thin > 0 else x.margin)
    return {"what": t.what, "margin": t.margin, "unit": t.unit, "thin": t.is_thin,
            "value": t.value, "op": t.op, "threshold": t.threshold}


def _tests_json(tests: Sequence[Test]) -> List[Dict[str, Any]]:
    return [{"what": t.what, "value": t.value, "op": t.op, "threshold": t.threshold, "unit": t.unit,
             "margin": t.margin, "holds": t.holds, "thin": t.is_thin} for t in tests]


def _score(fn, summary, kind: str):
    """(verdict, tests, missing) of a criterion function on a summary."""
    try:
        tests = list(fn(summary))
    except MissingResult as e:
        return ("not reproduced" if kind == "scored" else "check fails"), [], e.args[0]
    ok = all(t.holds for t in tests)
    if kind == "scored":
        return ("reproduced" if ok else "not reproduced"), tests, None
    return ("check passes" if ok else "check fails"), tests, None


def with_convention(summary: Mapping[str, Any], label: str) -> Optional[Mapping[str, Any]]:
    """The summary with ``closed_loop`` replaced by convention ``label``'s section; None if absent."""
    key = CONVENTIONS[label][0]
    if key == "closed_loop":
        return summary
    if not isinstance(summary.get(key), Mapping):
        return None
    s = dict(summary)
    s["closed_loop"] = summary[key]
    return s


def conventions_present(summary: Mapping[str, Any]) -> List[str]:
    return [k for k in CONVENTIONS if with_convention(summary, k) is not None]


def evaluate(summary: Mapping[str, Any], claims: Sequence[Claim] = None) -> List[Dict[str, Any]]:
    """One row per claim: id, claim, quote, source, kind, criterion, our number, verdict (one of VERDICTS),
    margin, tests; closed-loop rows the verdict under each convention present; changed rows the old criterion's."""
    rows = []
    present = conventions_present(summary)
    partial = bool(isinstance(summary.get("settings"), Mapping) and summary["settings"].get("only"))
    for c in (CLAIMS if claims is None else claims):
        missing = None
        try:
            number = c.number(summary)
        except MissingResult as e:
            number, missing = f"result missing: {e.args[0]}", e.args[0]
        row: Dict[str, Any] = {"id": c.id, "claim": c.claim, "quote": c.quote, "source": c.source, "kind": c.kind,
                               "criterion": c.criterion}
        if c.tests is not None:
            verdict, tests, miss = _score(c.tests, summary, c.kind)
            if miss is not None:
                missing = missing or miss
                number = f"result missing: {missing}"
            elif missing is not None:
                verdict = "not reproduced" if c.kind == "scored" else "check fails"
            if missing is not None and partial:
                verdict = "not run"  # its experiment was not among those a partial reproduction ran
            row.update(our_number=number, verdict=verdict, missing=missing, margin=_margin(tests),
                       tests=_tests_json(tests))
            if c.closed_loop:
                conv = {}
                for label in present:
                    sc = with_convention(summary, label)
                    v, t, m = _score(c.tests, sc, c.kind)
                    v = "not run" if m is not None and partial else v
                    try:
                        num = c.number(sc)
                    except MissingResult as e:
                        num = f"result missing: {e.args[0]}"
                    conv[label] = {"verdict": v, "our_number": num, "margin": _margin(t), "missing": m}
                row["conventions"] = conv
            if c.old is not None:
                v, t, m = _score(c.old.tests, summary, c.kind)
                row["old"] = {"criterion": c.old.text, "verdict": v, "margin": _margin(t), "missing": m}
        else:
            row.update(our_number=number, verdict=c.kind, missing=missing, margin=None, tests=[])
        rows.append(row)
    return rows


def counts(rows: Sequence[Mapping[str, Any]]) -> Dict[str, int]:
    out = {v: 0 for v in VERDICTS}
    for r in rows:
        out[r["verdict"]] += 1
    if not out["not run"]:
        del out["not run"]  # only a partial reproduction has the key
    return out


def convention_counts(rows: Sequence[Mapping[str, Any]], label: str) -> Optional[Dict[str, Any]]:
    """Scored claims reproduced when the closed-loop rows take convention ``label``'s verdicts; None if absent."""
    scored = [r for r in rows if r["kind"] == "scored"]
    if any(r.get("conventions") is not None and label not in r["conventions"] for r in scored):
        return None
    if not any(r.get("conventions") for r in scored):
        return None if label != "A" else {"reproduced": sum(r["verdict"] == "reproduced" for r in scored),
                                          "scored": len(scored), "failing": []}
    vs = {r["id"]: (r["conventions"][label]["verdict"] if r.get("conventions") else r["verdict"]) for r in scored}
    return {"reproduced": sum(v == "reproduced" for v in vs.values()), "scored": len(vs),
            "failing": [i for i, v in vs.items() if v != "reproduced"]}


def scoreboard_line(rows: Sequence[Mapping[str, Any]]) -> str:
    """``paper claims reproduced: N of M scored; method checks: K of L; ...`` (the line ``vrtcosim reproduce``
    ends with): the counts under convention (A), then (B)'s and (C)'s where the summary has them."""
    n = counts(rows)
    scored = n["reproduced"] + n["not reproduced"]
    checks = n["check passes"] + n["check fails"]
    failing = [f"#{r['id']}" for r in rows if r["verdict"] in ("not reproduced", "check fails")]
    line = (f"paper claims reproduced: {n['reproduced']} of {scored} scored; method checks: {n['check passes']} of "
            f"{checks}; paper inconsistent: {n['paper inconsistent']}; interpretation: {n['interpretation']}")
    line += f"; not reproduced: {', '.join(failing)}" if failing else ""
    if n.get("not run"):
        line += f"; not run (partial reproduction): {n['not run']}"
    others = []
    for label in ("B", "C"):
        cc = convention_counts(rows, label)
        if cc is not None:
            others.append(f"({label}) {cc['reproduced']} of {cc['scored']}")
    return line + (" [convention (A); " + ", ".join(others) + "]" if others else "")


def flips(rows: Sequence[Mapping[str, Any]]) -> Dict[str, List[int]]:
    """The changed rows whose verdict flipped with the new criterion: 'to reproduced', 'to not reproduced'."""
    out: Dict[str, List[int]] = {"to reproduced": [], "to not reproduced": [], "unchanged": []}
    for r in rows:
        if "old" not in r:
            continue
        if r["old"]["verdict"] == r["verdict"]:
            out["unchanged"].append(r["id"])
        elif r["verdict"] == "reproduced":
            out["to reproduced"].append(r["id"])
        else:
            out["to not reproduced"].append(r["id"])
    return out


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _num(x: float) -> str:
    a = abs(x)
    if a == 0:
        return "0"
    if a < 1e-3:
        return f"{x:+.1e}"
    return f"{x:+.3g}" if a < 100 else f"{x:+.0f}"


def margin_text(m: Optional[Mapping[str, Any]], named: bool = False) -> str:
    """'+0.26 dB', '-0.86 pp **thin**'; ``named``: the binding comparison after it (criteria of several)."""
    if not m:
        return "—"
    unit = f" {m['unit']}" if m["unit"] else ""
    return (f"{_num(m['margin'])}{unit}" + (" **thin**" if m["thin"] else "")
            + (f" ({m['what']})" if named and m.get("what") else ""))


def _bold(v: str) -> str:
    return f"**{v}**" if v in ("reproduced", "not reproduced", "check passes", "check fails") else v


def where_thruster_runs(summary: Mapping[str, Any]) -> List[str]:
    """Markdown lines: per convention and regime, the command at the closed-loop cutoff (beside #23)."""
    lines = ["| convention | regime | cutoff [rad/s] | voltage amplitude at the cutoff [V] | peak [V] | time near "
             f"f_max (\\|f\\| ≥ {NEAR_F_MAX:g} f_max) |", "|---|---|---|---|---|---|"]
    n = 0
    for label in conventions_present(summary):
        sc = with_convention(summary, label)
        for r in REGIMES:
            try:
                c = get(sc, f"closed_loop.command_at_cutoff.{r}")
                lines.append(f"| ({label}) | {r} | {get(sc, f'closed_loop.cutoff_rad_s.{r}'):.3g} | "
                             f"{c['amplitude_V']:.2f} | {c['peak_V']:.2f} | {100 * c['near_f_max_fraction']:.0f} % |")
                n += 1
            except (MissingResult, KeyError, TypeError):
                lines.append(f"| ({label}) | {r} | — | not in this summary | — | — |")
    return lines


def claims_markdown(rows: Sequence[Mapping[str, Any]], summary: Optional[Mapping[str, Any]] = None) -> str:
    """The claims table (markdown) with the scoreboard line above it and, after it, the conventions' verdicts,
    the changed criteria and where the thruster runs."""
    lines = [f"**{scoreboard_line(rows)}**", "",
             "Margin: how far the binding comparison is from its threshold, in the criterion's unit (pp = "
             "percentage points); positive, it holds by that much; negative, it fails by that much; **thin** under "
             f"{THIN_SHARE:.0%} of the threshold (of the allowed excess for a ratio), or under {THIN_DB:g} dB for an "
             "ordering without a threshold. The procedure behind every criterion: docs/reproduction.md.", "",
             "| # | the paper's sentence | where | class | criterion (ours, from the sentence) | our number | margin | "
             "verdict |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        quote = f"\"{r['quote']}\"" if r["quote"] else _cell(r["claim"])
        v = _bold(r["verdict"])
        if r.get("conventions"):
            v = "; ".join(f"({k}) {_bold(x['verdict'])}" for k, x in r["conventions"].items())
        named = len(r.get("tests") or []) > 1
        lines.append(f"| {r['id']} | {_cell(quote)} | {r['source']} | {r['kind']} | {_cell(r['criterion'])} | "
                     f"{_cell(r['our_number'])} | {_cell(margin_text(r.get('margin'), named))} | {v} |")
    cl_rows = [r for r in rows if r.get("conventions")]
    if cl_rows:
        labels = list(cl_rows[0]["conventions"])
        lines += ["", "**The closed-loop rows under each convention** (" + "; ".join(
            f"({k}) {CONVENTIONS[k][2]}" for k in labels) + "):", "",
            "| # | " + " | ".join(f"({k}) our number | ({k}) margin | ({k})" for k in labels) + " |",
            "|---|" + "---|---|---|" * len(labels)]
        for r in cl_rows:
            cells = []
            for k in labels:
                x = r["conventions"][k]
                cells += [_cell(x["our_number"]), _cell(margin_text(x["margin"], True)), _bold(x["verdict"])]
            lines.append(f"| {r['id']} | " + " | ".join(cells) + " |")
        for k in labels:
            cc = convention_counts(rows, k)
            if cc:
                lines.append("")
                lines.append(f"Under ({k}): {cc['reproduced']} of {cc['scored']} scored claims reproduced; not "
                             f"reproduced: {', '.join('#' + str(i) for i in cc['failing']) or 'none'}.")
    changed = [r for r in rows if "old" in r]
    if changed:
        fl = flips(rows)
        lines += ["", "**Changed criteria** (docs/reproduction.md says why; convention (A)): "
                  f"{len(fl['to reproduced'])} flipped to reproduced "
                  f"({', '.join('#' + str(i) for i in fl['to reproduced']) or 'none'}), "
                  f"{len(fl['to not reproduced'])} to not reproduced "
                  f"({', '.join('#' + str(i) for i in fl['to not reproduced']) or 'none'}), "
                  f"{len(fl['unchanged'])} kept their verdict "
                  f"({', '.join('#' + str(i) for i in fl['unchanged']) or 'none'}).", "",
                  "| # | the sentence | old criterion | old verdict | new criterion | new verdict |",
                  "|---|---|---|---|---|---|"]
        for r in changed:
            lines.append(f"| {r['id']} | \"{_cell(r['quote'])}\" | {_cell(r['old']['criterion'])} | "
                         f"{_bold(r['old']['verdict'])} ({_cell(margin_text(r['old']['margin']))}) | "
                         f"{_cell(r['criterion'])} | {_bold(r['verdict'])} ({_cell(margin_text(r['margin']))}) |")
    checks = [f"#{r['id']}" for r in rows if r["kind"] == "method check"]
    retired = [f"#{r['id']}" for r in rows if r["kind"] == "retired"]
    if checks or retired:
        lines += ["", "**Reclassified** (criteria unchanged): " + (
            f"{', '.join(checks)} are method checks (a pass designed into our inputs or an identity of the paper's "
            "numbers), counted apart from the paper's claims" if checks else "no method checks") + (
            f"; {', '.join(retired)} retired (no sentence of the paper to quote)." if retired else ".")]
    if summary is not None:
        lines += ["", "**Where the thruster runs** (beside #23): the command at each regime's co-simulated "
                  "closed-loop cutoff, interpolated in log ω between the grid points around it.", ""]
        lines += where_thruster_runs(summary)
    return "\n".join(lines) + "\n"


def tolerances() -> Dict[str, float]:
    return {k: v for k, v in vars(claims_rows).items()
            if k.isupper() and isinstance(v, (int, float)) and not isinstance(v, bool)}


def claims_document(summary: Mapping[str, Any], rows: Optional[Sequence[Mapping[str, Any]]] = None) -> str:
    """claims.md: the title and :func:`claims_markdown`."""
    rows = evaluate(summary) if rows is None else rows
    return "# The paper's claims, scored\n\n" + claims_markdown(rows, summary)


def claims_json(summary: Mapping[str, Any], rows: Optional[Sequence[Mapping[str, Any]]] = None) -> str:
    rows = evaluate(summary) if rows is None else rows
    conv = {k: convention_counts(rows, k) for k in conventions_present(summary)}
    return json.dumps({"scoreboard": scoreboard_line(rows), "counts": counts(rows), "conventions": conv,
                       "flips": flips(rows), "tolerances": tolerances(), "claims": rows},
                      indent=2, ensure_ascii=False) + "\n"


CLAIMS_FILES = ("claims.json", "claims.md")


def write_claims(out, summary: Mapping[str, Any], inputs=(), outputs=()) -> List[Dict[str, Any]]:
    """Evaluate every claim on ``summary`` and write ``claims.json`` and ``claims.md`` into ``out``.

    ``inputs``: files never written (the summary read); ``outputs``: other files of the same command.
    """
    rows = evaluate(summary)
    d = make_folder(out, "--out")
    write_text(d / "claims.json", claims_json(summary, rows), inputs, "claims", outputs)
    write_text(d / "claims.md", claims_document(summary, rows), inputs, "claims", outputs)
    return rows


def render_docs(doc_text: str, summary: Mapping[str, Any], source: str = "docs/data/summary.json") -> str:
    """``doc_text`` with the part between the markers replaced by the table generated from ``summary``."""
    if MARK_BEGIN not in doc_text or MARK_END not in doc_text:
        raise ValueError("the document has no generated claims table (markers missing)")
    head, rest = doc_text.split(MARK_BEGIN, 1)
    _, tail = rest.split(MARK_END, 1)
    return head + MARK_BEGIN + "\n\n" + claims_markdown(evaluate(summary), summary) + "\n" + MARK_END + tail


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vrtcosim.experiments.claims",
                                 description="score the paper's claims from a summary.json")
    ap.add_argument("--summary", type=Path, default=Path("docs/data/summary.json"), help="a reproduction's summary.json")
    ap.add_argument("--docs", type=Path, default=None, help="regenerate the claims table in this markdown file")
    ap.add_argument("--check", action="store_true", help="with --docs: exit 1 if the file is not what it would be")
    ap.add_argument("--out", type=Path, default=None, help="write claims.json and claims.md here")
    a = ap.parse_args(argv)
    outs = [(a.out / n, "claims") for n in CLAIMS_FILES] if a.out else []
    docs_out = [(a.docs, "--docs")] if a.docs and not a.check else []
    try:  # before anything is read or written: no output onto the summary, onto another output or a link
        for p, what in outs + docs_out:
            check_output(p, [a.summary], what, [o for o in outs + docs_out if o[0] != p])
    except OutputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        summary = json.loads(read_text(a.summary, what="--summary"))
        if not isinstance(summary, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as e:
        print(f"error: cannot read the summary {a.summary}: {e}", file=sys.stderr)
        return 2
    try:
        rows = write_claims(a.out, summary, [a.summary], docs_out) if a.out else evaluate(summary)
    except OutputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if a.docs:
        try:
            old = read_text(a.docs, what="--docs")
            new = render_docs(old, summary)
        except (OSError, ValueError) as e:
            print(f"error: {a.docs}: {e}", file=sys.stderr)
            return 2
        if a.check:
            if new != old:
                print(f"{a.docs} is not what {a.summary} gives: run without --check", file=sys.stderr)
                return 1
        elif new != old:
            try:
                write_text(a.docs, new, [a.summary], "--docs")
            except OutputError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2
    print(scoreboard_line(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
