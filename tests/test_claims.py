"""The claims scoreboard: every row classed, verdicts computed from the summary, the docs table generated exactly."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from vrtcosim.experiments import claims as cl

ROOT = Path(__file__).resolve().parents[1]
SUMMARY = ROOT / "docs" / "data" / "summary.json"
DOCS = ROOT / "docs" / "reproduction.md"


@pytest.fixture(scope="module")
def summary():
    return json.loads(SUMMARY.read_text(encoding="utf-8"))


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


def test_every_row_has_a_class_and_scored_rows_a_criterion():
    ids = [c.id for c in cl.CLAIMS]
    assert ids == sorted(set(ids)) and ids[0] == 1
    for c in cl.CLAIMS:
        assert c.kind in cl.KINDS and c.claim and c.source and c.criterion
        assert (c.holds is not None) == (c.kind == "scored")
    with pytest.raises(ValueError, match="criterion function"):
        cl.Claim(99, "x", "y", "scored", "z", lambda s: "")


def test_committed_summary_scores_every_row(summary):
    rows = cl.evaluate(summary)
    assert len(rows) == len(cl.CLAIMS)
    assert all(r["missing"] is None for r in rows), [r for r in rows if r["missing"]]
    n = cl.counts(rows)
    assert sum(n.values()) == len(rows) and n["reproduced"] + n["not reproduced"] >= 15
    line = cl.scoreboard_line(rows)
    assert line.startswith(f"paper claims reproduced: {n['reproduced']} of {n['reproduced'] + n['not reproduced']} "
                           "scored; paper inconsistent: ")
    for r in rows:
        assert (f"#{r['id']}," in line + ",") == (r["verdict"] == "not reproduced")


#: (row, summary key, a value past the row's tolerance in the direction that flips the committed verdict)
FLIPS = [
    (1, "transient.tau_star_fit", 0.38 * (1 + cl.TAU_REL_TOL) + 1e-4),
    (2, "transient.settling_over_period_fit", 1 + cl.SETTLING_REL_TOL + 0.01),
    (17, "open_loop.max_abs_db_error_below_cutoff.cruising", cl.GAIN_TOL_DB + 0.01),
    (22, "closed_loop.gain_db_low_omega.cruising", None),  # set to linear + GAIN_TOL_DB - 0.01 below
    (28, "disturbance.rms_error_observer_m", None),  # set above the PD's
    (29, "disturbance.observer_estimate_correlation", cl.ADEQUATE_CORRELATION - 0.01),
]


@pytest.mark.parametrize("row,key,value", FLIPS)
def test_perturbing_a_number_past_its_tolerance_flips_the_verdict(summary, row, key, value):
    before = _verdicts(summary)
    assert before[row] == "reproduced"
    if row == 22:
        value = summary["closed_loop"]["linear_gain_db_low_omega"]["cruising"] + cl.GAIN_TOL_DB - 0.01
    if row == 28:
        value = summary["disturbance"]["rms_error_pd_m"] * 1.01
    after = _verdicts(_set(summary, key, value))
    assert after[row] == "not reproduced"
    # nothing else moved
    assert {k: v for k, v in after.items() if k != row} == {k: v for k, v in before.items() if k != row}


def test_cutoff_rows_flip_both_ways(summary):
    """Row 18 (open-loop cutoffs within 20 %): one regime pushed to 21 % fails; row 24 (closed-loop cruising cutoff
    'close to' the linear one) passes when the cutoff is moved inside 20 % with the gains still off."""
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


def test_a_missing_result_is_not_reproduced_and_named(summary):
    s = copy.deepcopy(summary)
    del s["disturbance"]
    rows = {r["id"]: r for r in cl.evaluate(s)}
    assert rows[28]["verdict"] == "not reproduced" and rows[28]["missing"].startswith("disturbance.")
    assert "result missing: disturbance." in rows[28]["our_number"]
    s = _set(summary, "open_loop.cutoff_rad_s.cruising", float("nan"))  # no crossing on the grid
    assert {r["id"]: r for r in cl.evaluate(s)}[18]["verdict"] == "not reproduced"


def test_docs_table_is_exactly_what_the_committed_summary_gives(summary):
    text = DOCS.read_text(encoding="utf-8")
    assert cl.MARK_BEGIN in text and cl.MARK_END in text
    assert cl.render_docs(text, summary) == text
    assert cl.scoreboard_line(cl.evaluate(summary)) in text
    # and the check notices a change
    changed = _set(summary, "open_loop.max_abs_db_error_below_cutoff.cruising", 3.0)
    assert cl.render_docs(text, changed) != text


def test_command_line(tmp_path, capsys):
    assert cl.main(["--summary", str(SUMMARY), "--docs", str(DOCS), "--check"]) == 0
    assert capsys.readouterr().out.startswith("paper claims reproduced: ")
    doc = tmp_path / "r.md"
    doc.write_text(DOCS.read_text(encoding="utf-8").replace("| 17 |", "| 17a |"), encoding="utf-8")
    assert cl.main(["--summary", str(SUMMARY), "--docs", str(doc), "--check"]) == 1
    assert cl.main(["--summary", str(SUMMARY), "--docs", str(doc)]) == 0
    assert doc.read_text(encoding="utf-8") == DOCS.read_text(encoding="utf-8")
    assert cl.main(["--summary", str(tmp_path / "none.json")]) == 2
    assert "none.json" in capsys.readouterr().err
    out = tmp_path / "o"
    assert cl.main(["--summary", str(SUMMARY), "--out", str(out)]) == 0
    j = json.loads((out / "claims.json").read_text(encoding="utf-8"))
    assert j["scoreboard"] in (out / "claims.md").read_text(encoding="utf-8")
    assert j["tolerances"]["GAIN_TOL_DB"] == cl.GAIN_TOL_DB and len(j["claims"]) == len(cl.CLAIMS)
