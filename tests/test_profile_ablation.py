"""The ablation preset: its groups, and the rule that names the switch carrying a claim (a made-up sweep)."""
from types import SimpleNamespace

import pytest

from experiment import claims as paper_claims
from experiment.ablation import (CLAIMS, ablation_groups, carriers, claim_rows, session_switches, summary_block,
                                 variants)
from experiment.spec import spec_from_preset
from rig_interfaces import profile


def test_a_session_reads_the_engines_the_encoders_and_its_own_agents_switches():
    """From profile.READERS, in declared order (the variants' order, so the groups' names and the cache keys keep)."""
    world = ["collision_order", "paddle_limits", "wall_bounce", "serve_paddle", "first_observation", "rally_cap",
             "bins"]
    assert session_switches("random") == world
    assert session_switches("cfl") == world + ["belief", "action_precision", "gamma_update", "cl_table", "cl_credit"]
    assert session_switches("aif") == world + ["action_precision", "efe_modalities", "c_sign"]
    assert session_switches("dp") == world + ["action_precision", "c_sign", "dp_plan", "dp_risk", "dp_horizon"]


def test_every_variant_flips_exactly_one_switch_from_its_side():
    names = session_switches("cfl")
    assert "belief" in names and "dp_plan" not in names and "minute_clock" not in names
    authors = dict(variants("cfl"))["authors"]
    for label, sw in variants("cfl"):
        if label.startswith("authors -"):
            assert set(authors) - set(sw) == {label.split(" -")[1]}
        if label.startswith("corrected +"):
            assert list(sw) == [label.split(" +")[1]]
    spec = spec_from_preset("ablation", seeds=1)
    assert spec.groups == ablation_groups()
    cfg = spec.config(next(g for g in spec.groups if g.name == "CFL-4 @corrected +belief"), 0)
    assert cfg.switches == {"belief": "authors"} and cfg.agent_params == {"memory": 4}


def _episodes(learning: bool, seed: int):
    out, tick = [], 0
    for i in range(20):
        hits = (0 if i < 5 else 3 + seed % 2) if learning else 1
        steps = 50 + 250 * (hits > 0) if learning else 100
        out.append(SimpleNamespace(hits=hits, start_tick=tick, end_tick=tick + steps, start_s=tick * 0.06))
        tick += steps + 160
    return out


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_the_switch_whose_flip_breaks_the_claim_is_named():
    claim = paper_claims.BY_KEY["cfl4-improves"]
    episodes = {}
    for label, _ in variants("cfl", "CFL-4"):
        learning = label.startswith("authors") and label != "authors -belief"
        for seed in range(20):  # 20: the preset's power; Holm over ~30 variants needs it
            episodes[(f"CFL-4 @{label}", seed)] = _episodes(learning, seed)
    rows = claim_rows({"episodes": episodes}, claim, boxes={}, n_boot=50)
    by = {r["variant"]: r for r in rows}
    assert by["authors"]["holds"] and not by["corrected"]["holds"] and by["authors"]["n"] == 20
    need, alone = carriers(rows)
    assert need == ["belief"] and alone == []
    assert set(profile.PROFILES["authors"]) >= set(session_switches("cfl"))
    # Holm over the claim's whole family: every variant's test, corrected together
    tests = [t for r in rows for t in r["tests"]]
    assert len(tests) == len(rows) and all(t.p_holm >= t.p for t in tests if t.p == t.p)
    assert by["authors"]["tests"][0].p_holm == pytest.approx(min(1.0, sum(t.p == t.p for t in tests) * by["authors"]["tests"][0].p))


def test_only_the_flipped_groups_are_played_with_every_switch_flipped():
    names = {g.name.split(" @")[0]: [] for g in ablation_groups()}
    for g in ablation_groups():
        names[g.name.split(" @")[0]].append(g.name.split(" @")[1])
    assert len(names["CFL-4"]) == 2 + 2 * len(session_switches("cfl"))
    assert len(names["AIF-1"]) == 2 + 2 * len(session_switches("aif"))
    assert sorted(names["CFL-1"]) == ["authors", "authors -belief", "corrected", "corrected +belief"]
    for g in ("DP-2", "DP-5", "DP-10", "DP-20"):
        assert names[g] == ["authors", "corrected"]
    assert {g for c in CLAIMS for g in c.groups} == set(names)


def test_fidelity_md_holds_the_summary_of_the_shipped_ablation():
    """docs/fidelity.md and docs/results/ablation/ablation.md say the same (sync_fidelity writes one from the other)."""
    from pathlib import Path

    docs = Path(__file__).resolve().parents[1] / "docs"
    assert summary_block((docs / "fidelity.md").read_text()) == summary_block(
        (docs / "results" / "ablation" / "ablation.md").read_text())


def test_the_ablation_registers_its_own_preset_with_its_own_report():
    from experiment import ablation
    from experiment.spec import PRESETS, SweepError

    p = PRESETS["ablation"]
    assert p is ablation.PRESET and p.report is ablation.write_ablation_report and p.own_switches
    assert (p.seeds, p.episodes) == (20, 70)
    with pytest.raises(SweepError, match="the ablation preset sets every group's switches itself"):
        spec_from_preset("ablation", switches={"belief": "authors"})
    assert PRESETS["paper"].report is None and not PRESETS["paper"].own_switches


def _row(variant: str, holds: bool) -> dict:
    return {"variant": variant, "tests": [], "holds": holds, "n": 0}


def test_a_switch_named_for_a_claim_that_does_not_hold_is_said_to_hold_it_back():
    """The fourth column names switches that turn a verdict; for a claim that does not hold that is a switch whose
    removal makes it hold, and the words must say so (not 'carry')."""
    from experiment.ablation import SWITCH_COLUMN, summary_markdown

    claim = paper_claims.BY_KEY["cfl4-improves"]
    rows = [_row("authors", False), _row("corrected", False), _row("authors -bins", True),
            _row("authors -belief", False), _row("corrected +belief", True), _row("corrected +bins", False)]
    lines = summary_markdown({"episodes": {("CFL-4 @authors", 0): []}, "config": {"episodes": 70}}, [(claim, rows)])
    assert any(SWITCH_COLUMN in ln for ln in lines) and "or hold it back" in SWITCH_COLUMN
    row = next(ln for ln in lines if ln.startswith("| **cfl4-improves**"))
    switches = row.rsplit("|", 2)[1]
    assert "held back on the authors' side by `bins` (without any one of them: holds)" in switches
    assert "carried on the corrected rig by `belief` alone (then: holds)" in switches
    assert "carried on the authors' side" not in switches and "`belief`" not in switches.split(";")[0]


def test_the_switch_phrases_follow_each_sides_verdict():
    from experiment.ablation import switch_phrases

    effect, null = paper_claims.BY_KEY["cfl-memory"], paper_claims.BY_KEY["aif-null"]
    assert switch_phrases(effect, True, True, ["belief"], ["bins"]) == [
        "carried on the authors' side by `belief` (without any one of them: does not hold)",
        "broken on the corrected rig by `bins` alone (then: does not hold)"]
    assert switch_phrases(effect, True, False, [], []) == []
    # a null that is not shown: a switch whose removal shows it holds it back, and the verdict words are the null's
    held = switch_phrases(null, False, False, ["bins", "belief"], [])
    assert held == ["held back on the authors' side by `bins`, `belief` (without any one of them: "
                    "holds: equivalent within +-0.2)"]
