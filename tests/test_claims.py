"""The claims scoreboard: every row classed and quoting its sentence, method checks counted apart, verdicts
computed from the summary and flipping where a number crosses its threshold, margins shown, the closed-loop rows
under every convention, the docs table and docs/claims.md generated exactly from the committed summary."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from vrtcosim.experiments import claims as cl

ROOT = Path(__file__).resolve().parents[1]
SUMMARY = ROOT / "docs" / "data" / "summary.json"
DOCS = ROOT / "docs" / "reproduction.md"
CLAIMS_MD = ROOT / "docs" / "claims.md"
CLAIMS_JSON = ROOT / "docs" / "claims.json"


@pytest.fixture(scope="module")
def summary():
    return json.loads(SUMMARY.read_text(encoding="utf-8"))


def _rows(s):
    return {r["id"]: r for r in cl.evaluate(s)}


def _verdicts(s):
    return {r["id"]: r["verdict"] for r in cl.evaluate(s)}


def _set(s, dotted, value):
    s = copy.deepcopy(s)
    node = s
    parts = dotted.split(".")
    for p in parts[:-1]:
        node = node[p]
    node[parts[-1]] = value
    return s


def _get(s, dotted):
    for p in dotted.split("."):
        s = s[p]
    return s


def test_every_row_has_a_class_a_sentence_and_scored_rows_a_criterion():
    ids = [c.id for c in cl.CLAIMS]
    assert ids == sorted(set(ids)) and ids[0] == 1
    for c in cl.CLAIMS:
        assert c.kind in cl.KINDS and c.claim and c.source and c.criterion
        assert (c.tests is not None) == (c.kind in ("scored", "method check"))
        assert (c.holds is not None) == (c.kind in ("scored", "method check"))
        assert c.quote or c.kind == "retired", c.id
        assert c.source.startswith("Sec.") or c.kind == "retired", c.id
    with pytest.raises(ValueError, match="criterion function"):
        cl.Claim(99, "x", "y", "scored", "z", lambda s: "", quote="q")
    with pytest.raises(ValueError, match="quotes the paper"):
        cl.Claim(99, "x", "y", "interpretation", "z", lambda s: "")
    kinds = {c.id: c.kind for c in cl.CLAIMS}
    # the method checks (designed in, or identities) and the retired row; ids stay stable, new rows from 33
    assert [i for i, k in kinds.items() if k == "method check"] == [1, 2, 3, 7]
    assert [i for i, k in kinds.items() if k == "retired"] == [30]
    assert {33, 34, 35, 36, 37} <= {i for i, k in kinds.items() if k == "paper inconsistent"}


def test_method_checks_are_counted_apart(summary):
    rows = cl.evaluate(summary)
    n = cl.counts(rows)
    assert sum(n.values()) == len(rows)
    line = cl.scoreboard_line(rows)
    scored = n["reproduced"] + n["not reproduced"]
    assert line.startswith(f"paper claims reproduced: {n['reproduced']} of {scored} scored; method checks: "
                           f"{n['check passes']} of {n['check passes'] + n['check fails']}; paper inconsistent: "
                           f"{n['paper inconsistent']}; interpretation: {n['interpretation']}")
    assert n["check passes"] + n["check fails"] == 4 and scored == 16  # 14, and #40, #41 (the observer variants)
    # a failing method check moves the method-check count, not the claims'
    s = _set(summary, "transient.tau_star_fit", 0.38 * (1 + cl.TAU_REL_TOL) + 1e-3)
    rows2 = cl.evaluate(s)
    n2 = cl.counts(rows2)
    assert n2["check fails"] == n["check fails"] + 1
    assert (n2["reproduced"], n2["not reproduced"]) == (n["reproduced"], n["not reproduced"])
    assert "#1" in cl.scoreboard_line(rows2)
    for r in rows:
        assert (f"#{r['id']}," in line.split(" [")[0] + ",") == (r["verdict"] in ("not reproduced", "check fails"))


def test_committed_summary_scores_every_row(summary):
    rows = cl.evaluate(summary)
    assert len(rows) == len(cl.CLAIMS)
    assert all(r["missing"] is None for r in rows), [r for r in rows if r["missing"]]
    for r in rows:
        if r["kind"] in ("scored", "method check"):
            assert r["margin"] is not None and r["tests"], r["id"]
            passes = r["verdict"] in ("reproduced", "check passes")
            assert (r["margin"]["margin"] >= 0) if passes else (r["margin"]["margin"] <= 0), r["id"]


#: (row, summary key, threshold in the key's units, which side holds): one per criterion kind -- a tolerance
#: band (within), an upper bound (at most), a lower bound (above), a ratio, a comparison without a threshold
def _lin(s, loop, end):
    return s[loop][f"linear_gain_db_{end}_omega"]["cruising"]


CROSSINGS = [
    # within ±TAU_REL_TOL of 0.38 (method check)
    (1, "transient.tau_star_fit", lambda s: 0.38 * (1 + cl.TAU_REL_TOL), "below"),
    # at most GAIN_TOL_DB
    (17, "open_loop.max_abs_db_error_below_cutoff.cruising", lambda s: cl.GAIN_TOL_DB, "below"),
    # a ratio at most NEARLY_IDENTICAL_RATIO: move the largest cutoff
    (19, "open_loop.cutoff_rad_s.cruising",
     lambda s: cl.NEARLY_IDENTICAL_RATIO * min(s["open_loop"]["cutoff_rad_s"].values()), "below"),
    # more than GAIN_TOL_DB off
    (22, "closed_loop.gain_db_low_omega.cruising", lambda s: _lin(s, "closed_loop", "low") + cl.GAIN_TOL_DB, "above"),
    (32, "closed_loop.gain_db_high_omega.cruising", lambda s: _lin(s, "closed_loop", "high") - cl.GAIN_TOL_DB, "below"),
    # a comparison without a threshold
    (28, "disturbance.rms_error_observer_m", lambda s: s["disturbance"]["rms_error_pd_m"], "below"),
    # a lower bound
    (29, "disturbance.observer_estimate_correlation", lambda s: cl.ADEQUATE_CORRELATION, "above"),
]


@pytest.mark.parametrize("row,key,threshold,side", CROSSINGS)
def test_a_verdict_flips_when_its_number_crosses_the_threshold(summary, row, key, threshold, side):
    t = threshold(summary)
    eps = 1e-6 * max(1.0, abs(t))
    inside, outside = (t - eps, t + eps) if side == "below" else (t + eps, t - eps)
    good, bad = _rows(_set(summary, key, inside)), _rows(_set(summary, key, outside))
    passes = "check passes" if good[row]["kind"] == "method check" else "reproduced"
    fails = "check fails" if good[row]["kind"] == "method check" else "not reproduced"
    assert good[row]["verdict"] == passes and bad[row]["verdict"] == fails
    # the margin is tiny and marked thin on both sides, positive inside, negative outside
    assert good[row]["margin"]["margin"] >= 0 > bad[row]["margin"]["margin"]
    assert good[row]["margin"]["thin"] and bad[row]["margin"]["thin"]
    # nothing else moved, except rows that read the same number
    before = _verdicts(summary)
    others = {19: {18, 31}, 22: {24}, 32: {24}}.get(row, set())
    for k in before:
        if k not in others | {row}:
            assert bad[k]["verdict"] == before[k], (row, k)


def test_saturation_rows_flip_at_their_fractions(summary):
    """#26 (transition and docking at most 1 % at V_max up to the cutoff) and #25 (cruising more than 5 % up to its
    cutoff, and more than the others): set the fractions on each side of the thresholds."""
    def with_sat(s, regime, frac):
        s = copy.deepcopy(s)
        wc = s["closed_loop"]["cutoff_rad_s"][regime]
        s["closed_loop"]["saturated_fraction_by_omega"][regime] = [
            [w, (frac if w <= wc else f)] for w, f in s["closed_loop"]["saturated_fraction_by_omega"][regime]]
        return s

    s = with_sat(with_sat(summary, "docking", 0.0), "transition", 0.0)
    assert _verdicts(with_sat(s, "docking", cl.WITHIN_CAPACITY_FRACTION - 1e-6))[26] == "reproduced"
    assert _verdicts(with_sat(s, "docking", cl.WITHIN_CAPACITY_FRACTION + 1e-6))[26] == "not reproduced"
    # cruising is not in #26 any more (the paper says it exceeds the capacity)
    assert _verdicts(with_sat(s, "cruising", 0.5))[26] == "reproduced"
    assert _verdicts(with_sat(s, "cruising", cl.BEYOND_CAPACITY_FRACTION + 1e-6))[25] == "reproduced"
    assert _verdicts(with_sat(s, "cruising", cl.BEYOND_CAPACITY_FRACTION - 1e-6))[25] == "not reproduced"
    # ... and must be beyond capacity *more than the other regimes*
    s2 = with_sat(with_sat(s, "cruising", 0.3), "docking", 0.31)
    assert _verdicts(s2)[25] == "not reproduced"
    # the old criterion (any frequency, cruising alone) is kept beside it
    r = _rows(summary)[25]
    assert r["old"]["verdict"] == "reproduced" and r["verdict"] == "not reproduced"


def test_cutoff_rows_flip_both_ways(summary):
    lin = summary["open_loop"]["linear_cutoff_rad_s"]["docking"]
    assert _verdicts(summary)[18] == "reproduced"
    assert _verdicts(_set(summary, "open_loop.cutoff_rad_s.docking", lin * 1.21))[18] == "not reproduced"
    assert _verdicts(_set(summary, "open_loop.cutoff_rad_s.docking", lin * 1.19))[18] == "reproduced"
    lin_c = summary["closed_loop"]["linear_cutoff_rad_s"]["cruising"]
    v = _verdicts(_set(summary, "closed_loop.cutoff_rad_s.cruising", lin_c * 1.19))[24]
    low_off = abs(summary["closed_loop"]["gain_db_low_omega"]["cruising"]
                  - summary["closed_loop"]["linear_gain_db_low_omega"]["cruising"])
    assert v == ("reproduced" if low_off > cl.GAIN_TOL_DB else "not reproduced")


def test_orderings_flip(summary):
    s = _set(summary, "open_loop.gain_db_low_omega.cruising", summary["open_loop"]["gain_db_low_omega"]["docking"] + 1)
    assert _verdicts(summary)[20] == "reproduced" and _verdicts(s)[20] == "not reproduced"
    s = _set(summary, "open_loop.gain_db_high_omega.docking", summary["open_loop"]["gain_db_high_omega"]["cruising"] + 1)
    assert _verdicts(summary)[21] == "reproduced" and _verdicts(s)[21] == "not reproduced"
    # #21 now also asks the linear model's prediction
    s = _set(summary, "open_loop.linear_gain_db_high_omega.docking",
             summary["open_loop"]["linear_gain_db_high_omega"]["cruising"] + 1)
    r = _rows(s)[21]
    assert r["verdict"] == "not reproduced" and r["old"]["verdict"] == "reproduced"


def test_margins_and_the_thin_flag(summary):
    rows = _rows(summary)
    m19 = rows[19]["margin"]  # 10 % of the allowed excess 0.25
    ratio = max(summary["open_loop"]["cutoff_rad_s"].values()) / min(summary["open_loop"]["cutoff_rad_s"].values())
    assert m19["margin"] == pytest.approx(cl.NEARLY_IDENTICAL_RATIO - ratio)
    assert m19["thin"] == (abs(cl.NEARLY_IDENTICAL_RATIO - ratio) < 0.1 * (cl.NEARLY_IDENTICAL_RATIO - 1))
    m31 = rows[31]["margin"]  # a dB comparison without a threshold: thin under 0.5 dB
    assert m31["unit"] == "dB" and m31["thin"] == (abs(m31["margin"]) < cl.THIN_DB)
    m24 = rows[24]["margin"]  # the cruising cutoff, in points of the 20 % band
    rel = summary["closed_loop"]["cutoff_rad_s"]["cruising"] / summary["closed_loop"]["linear_cutoff_rad_s"]["cruising"] - 1
    assert m24["unit"] == "pp" and m24["margin"] == pytest.approx(20.0 - 100 * abs(rel))
    md = cl.claims_markdown(cl.evaluate(summary), summary)
    assert "**thin**" in md
    t = cl.Test("x", 1.0, "<=", 1.0, "dB", 0.05)
    assert t.holds and t.margin == 0 and t.is_thin
    with pytest.raises(ValueError):
        cl.Test("x", 1.0, "==", 1.0, "", 0.1)


def test_closed_loop_rows_under_every_convention_present(summary):
    rows = cl.evaluate(summary)
    present = cl.conventions_present(summary)
    assert present[0] == "A"
    for r in rows:
        c = next(x for x in cl.CLAIMS if x.id == r["id"])
        if c.closed_loop:
            assert list(r["conventions"]) == present
            assert r["conventions"]["A"]["verdict"] == r["verdict"]
        else:
            assert "conventions" not in r
    # a convention section that differs moves its own verdicts only
    s = copy.deepcopy(summary)
    s["closed_loop_force"] = copy.deepcopy(summary["closed_loop"])
    s["closed_loop_force"]["gain_db_low_omega"]["cruising"] = _lin(summary, "closed_loop", "low")
    rr = _rows(s)
    assert rr[22]["conventions"]["A"]["verdict"] == "reproduced"
    assert rr[22]["conventions"]["C"]["verdict"] == "not reproduced" and rr[22]["verdict"] == "reproduced"
    assert "(C) " in cl.scoreboard_line(list(rr.values()))


def test_a_missing_result_is_not_reproduced_and_named(summary):
    s = copy.deepcopy(summary)
    del s["disturbance"]
    rows = _rows(s)
    assert rows[28]["verdict"] == "not reproduced" and rows[28]["missing"].startswith("disturbance.")
    assert "result missing: disturbance." in rows[28]["our_number"]
    s = _set(summary, "open_loop.cutoff_rad_s.cruising", float("nan"))  # no crossing on the grid
    assert _rows(s)[18]["verdict"] == "not reproduced"


def test_docs_table_is_exactly_what_the_committed_summary_gives(summary):
    text = DOCS.read_text(encoding="utf-8")
    assert cl.MARK_BEGIN in text and cl.MARK_END in text
    assert cl.render_docs(text, summary) == text
    assert cl.scoreboard_line(cl.evaluate(summary)) in text
    changed = _set(summary, "open_loop.max_abs_db_error_below_cutoff.cruising", 3.0)
    assert cl.render_docs(text, changed) != text


def test_committed_claims_files_are_regenerated_exactly_from_the_committed_summary(summary, tmp_path):
    cl.write_claims(tmp_path, summary)
    assert (tmp_path / "claims.md").read_text(encoding="utf-8") == CLAIMS_MD.read_text(encoding="utf-8")
    assert (tmp_path / "claims.json").read_text(encoding="utf-8") == CLAIMS_JSON.read_text(encoding="utf-8")


def test_command_line(tmp_path, capsys):
    assert cl.main(["--summary", str(SUMMARY), "--docs", str(DOCS), "--check"]) == 0
    assert capsys.readouterr().out.startswith("paper claims reproduced: ")
    doc = tmp_path / "r.md"
    doc.write_text(DOCS.read_text(encoding="utf-8").replace(cl.MARK_BEGIN + "\n\n**", cl.MARK_BEGIN + "\n\n**x", 1),
                   encoding="utf-8")
    assert cl.main(["--summary", str(SUMMARY), "--docs", str(doc), "--check"]) == 1
    assert cl.main(["--summary", str(SUMMARY), "--docs", str(doc)]) == 0
    assert doc.read_text(encoding="utf-8") == DOCS.read_text(encoding="utf-8")
    assert cl.main(["--summary", str(tmp_path / "none.json")]) == 2
    assert "none.json" in capsys.readouterr().err
    bad = tmp_path / "list.json"
    bad.write_text("[1, 2]", encoding="utf-8")
    assert cl.main(["--summary", str(bad)]) == 2
    assert "list.json" in capsys.readouterr().err
    out = tmp_path / "o"
    assert cl.main(["--summary", str(SUMMARY), "--out", str(out)]) == 0
    j = json.loads((out / "claims.json").read_text(encoding="utf-8"))
    assert j["scoreboard"] in (out / "claims.md").read_text(encoding="utf-8")
    assert j["tolerances"]["GAIN_TOL_DB"] == cl.GAIN_TOL_DB and len(j["claims"]) == len(cl.CLAIMS)
    assert set(j["flips"]) == {"to reproduced", "to not reproduced", "unchanged"}
