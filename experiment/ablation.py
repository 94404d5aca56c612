"""The ablation: which authors'-code choice carries each of the paper's claims (`rig experiment --preset ablation`).

The claims are the paper's, in its words (experiment/claims.py: section, sentence, test as stated; a null by
equivalence within +-0.2 hits per rally). Each claim's groups are played under the authors' profile and the
corrected agents and, for the groups in FLIPPED, with each switch those sessions read flipped ALONE from each
side ("authors -X": the profile without X; "corrected +X": the corrected rig with only X). The three timing
switches change no session: they are applied to the same sessions at analysis time (authors' side: the
authors' timing; corrected side: the rig's). The culture claim is compared with the same aggregation on both
sides (per-minute mean, as the cultures' figure), on each side's clock.

Power: every row is SEEDS (20) sessions per group, and p values are Holm-corrected within each claim over all
its variants (and its groups); every r has a bootstrap 95 % interval. A switch is named for a claim when flipping it
alone changes the claim's verdict on that side: it CARRIES a claim that holds there and HOLDS BACK one that does
not (the table's words say which, switch_phrases). Rows kept to fit 30 minutes on an idle 2-core machine (per-session
CPU seconds measured in docs/fidelity.md): CFL-4 and AIF-1 with every flip, CFL-1 with `belief` only (the
switch its claim turns on), the DP-T groups authors' and corrected only: their horizon null holds by construction
(experiment/claims.py, BALL_BLIND) and the authors' DP model is not reproduced by any switch (docs/fidelity.md).

ablation.md is the one document of which switch carries what: docs/fidelity.md holds a copy of its summary,
written by sync_fidelity (and a test checks the two agree).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Dict, List, Tuple

from experiment import claims as paper_claims
from experiment.authors_timing import session_windows
from experiment.spec import Group, Preset, parse_group, register_preset
from experiment.tables import load_bio, load_sweep
from rig_interfaces import profile

TIMING = profile.read_by("timing")
AUTHORS_TIMING = {n: profile.SWITCHES[n].authors for n in TIMING}
SEEDS = 20
# the groups played with every switch flipped alone; CFL-1 with belief only; every other group authors' and
# corrected only (the module's docstring says why)
FLIPPED = {"CFL-4", "AIF-1"}
BELIEF_ONLY = {"CFL-1"}
CLAIMS = paper_claims.CLAIMS
BEGIN, END = "<!-- ablation-summary:begin -->", "<!-- ablation-summary:end -->"


def session_switches(agent: str) -> List[str]:
    """The non-timing switches a session of this agent reads (rig_interfaces.profile.READERS), in their declared
    order: the engine's, the encoder's and the agent's own."""
    reads = set(profile.read_by("engine") + profile.read_by("encoder") + profile.read_by(agent))
    return [name for name in profile.SWITCHES if name in reads]


def variants(agent: str, group: str = "") -> List[Tuple[str, Dict[str, str]]]:
    """(label, switches) of every variant a group is played in."""
    names = session_switches(agent)
    authors = {n: profile.SWITCHES[n].authors for n in names}
    out = [("authors", authors), ("corrected", {})]
    if group and group not in FLIPPED and group not in BELIEF_ONLY:
        return out
    if group in BELIEF_ONLY:
        names = [n for n in names if n == "belief"]
    out += [(f"authors -{n}", {k: v for k, v in authors.items() if k != n}) for n in names]
    out += [(f"corrected +{n}", {n: authors[n]}) for n in names]
    return out


def base_groups() -> List[str]:
    seen: List[str] = []
    for c in CLAIMS:
        for g in c.groups:
            if g not in seen:
                seen.append(g)
    return seen


def ablation_groups() -> Tuple[Group, ...]:
    out = []
    for name in base_groups():
        g = parse_group(name)
        for label, sw in variants(g.agent, name):
            out.append(Group(f"{name} @{label}", g.agent, dict(g.params), profile.normalise(sw)))
    return tuple(out)


# ---------------------------------------------------------------------------------------------- analysis
def _windows(sweep: dict, group: str, timing: Dict[str, str]) -> Tuple[List[float], List[float]]:
    seeds = sorted(s for (g, s) in sweep["episodes"] if g == group)
    pairs = [session_windows(sweep["episodes"][(group, s)], timing) for s in seeds]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def claim_labels(claim) -> List[str]:
    """The variants every group of the claim was played in (in the first group's order)."""
    labels = [label for label, _ in variants(parse_group(claim.groups[0]).agent, claim.groups[0])]
    for g in claim.groups[1:]:
        theirs = {label for label, _ in variants(parse_group(g).agent, g)}
        labels = [label for label in labels if label in theirs]
    return labels


def _variant_tests(claim, sweep: dict, label: str, timing: Dict[str, str], boxes, n_boot: int):
    windows = lambda g: _windows(sweep, f"{g} @{label}", timing)  # noqa: E731
    # the cultures' aggregation on both sides: per-minute means, on this side's clock
    culture = lambda g: _windows(sweep, f"{g} @{label}", dict(timing, aggregation="per-minute-mean"))  # noqa: E731
    return paper_claims.claim_tests(claim, windows, culture, boxes, n_boot=n_boot)


def claim_rows(sweep: dict, claim, boxes=None, n_boot: int = 1000) -> List[dict]:
    """One row per variant: its tests (Holm over the whole claim: every variant, every group) and verdict."""
    if boxes is None:
        boxes = {(g, w): v for (g, w, m), v in load_bio()[0].items() if m == "average_rally_length"}
    plan = []
    for label in claim_labels(claim):
        plan.append((label, label, AUTHORS_TIMING if label.startswith("authors") else {}))
    for n in TIMING:  # analysis-only flips, on the same sessions
        plan.append((f"authors -{n}", "authors", {k: v for k, v in AUTHORS_TIMING.items() if k != n}))
        plan.append((f"corrected +{n}", "corrected", {n: AUTHORS_TIMING[n]}))
    rows = [{"variant": v, "tests": _variant_tests(claim, sweep, label, timing, boxes, n_boot)}
            for v, label, timing in plan]
    paper_claims.holm_family([t for r in rows for t in r["tests"]])
    for r in rows:
        r["holds"] = paper_claims.claim_holds(r["tests"])
        r["n"] = min((t.n for t in r["tests"]), default=0)
    return rows


def carriers(rows: List[dict]) -> Tuple[List[str], List[str]]:
    """(switches the authors' verdict needs, switches that alone turn the corrected verdict)."""
    by = {r["variant"]: r for r in rows}
    a, c = by["authors"]["holds"], by["corrected"]["holds"]
    need = [v.split(" -")[1] for v, r in by.items() if v.startswith("authors -") and r["holds"] != a]
    alone = [v.split(" +")[1] for v, r in by.items() if v.startswith("corrected +") and r["holds"] != c]
    return need, alone


# the fourth column: a switch named there turns a verdict, which for a claim that holds means it carries it and
# for one that does not means it holds it back (each phrase says which)
SWITCH_COLUMN = "the switch(es) that carry it, or hold it back"


def _names(switches: List[str]) -> str:
    return ", ".join(f"`{n}`" for n in switches)


def switch_phrases(claim, authors_holds: bool, corrected_holds: bool, need: List[str], alone: List[str]) -> List[str]:
    """The fourth column's phrases, worded by each side's verdict: on the authors' side the switches whose removal
    alone turns it (carry it if it holds, hold it back if not), on the corrected rig those that alone turn it."""
    phrases = []
    if need:
        turned = paper_claims.verdict_word(claim, not authors_holds)
        phrases.append((f"carried on the authors' side by {_names(need)} (without any one of them: {turned})"
                        if authors_holds else
                        f"held back on the authors' side by {_names(need)} (without any one of them: {turned})"))
    if alone:
        turned = paper_claims.verdict_word(claim, not corrected_holds)
        phrases.append((f"broken on the corrected rig by {_names(alone)} alone (then: {turned})" if corrected_holds
                        else f"carried on the corrected rig by {_names(alone)} alone (then: {turned})"))
    return phrases


def _cell(claim, r: dict) -> str:
    word = paper_claims.verdict_word(claim, r["holds"])
    parts = [f"{t.subject}: {t.values.split(';')[0]}, p(Holm) = {paper_claims._p(t.p_holm)}, r = "
             f"{paper_claims._r(t.r)} [{paper_claims._r(t.r_ci[0])}, {paper_claims._r(t.r_ci[1])}]"
             for t in r["tests"]]
    return f"{word} ({'; '.join(parts) or 'no sessions'}; N = {r['n']})"


def summary_markdown(sweep: dict, results) -> List[str]:
    seeds = sorted({s for (_, s) in sweep["episodes"]})
    lines = [BEGIN, "",
             f"Seeds per row: {len(seeds)}; episodes per session: {sweep['config'].get('episodes')}. "
             "Authors' side: the authors' timing (rally-tick minutes, their 0-5 split, per-minute means); corrected "
             "side: the rig's (simulated minutes, rally start, per-rally mean); the culture claim per-minute means "
             "on both sides. Holm within each claim (all its variants and groups); r with a bootstrap 95 % CI; "
             "a null by TOST within +-0.2 hits per rally (experiment/claims.py, experiment/ablation.py).", "",
             f"| claim (the paper's words) | authors' profile | corrected | {SWITCH_COLUMN} |",
             "|---|---|---|---|"]
    for claim, rows in results:
        by = {r["variant"]: r for r in rows}
        need, alone = carriers(rows)
        carry = switch_phrases(claim, by["authors"]["holds"], by["corrected"]["holds"], need, alone)
        if claim.construction:
            carry.append("holds by construction: " + claim.construction)
        quote = claim.quote.replace("|", "/")
        lines.append(f"| **{claim.key}**: \"{quote}\" | {_cell(claim, by['authors'])} | "
                     f"{_cell(claim, by['corrected'])} | {'; '.join(carry) or 'no single switch'} |")
    return lines + ["", END]


def ablation_markdown(sweep: dict, n_boot: int = 1000) -> str:
    boxes = {(g, w): v for (g, w, m), v in load_bio()[0].items() if m == "average_rally_length"}
    results = [(c, claim_rows(sweep, c, boxes, n_boot)) for c in CLAIMS]
    lines = ["# Ablation: which authors'-code choice carries each of the paper's claims", "",
             *summary_markdown(sweep, results)]
    for claim, rows in results:
        lines += ["", f"## {claim.key}", "", f"{claim.section}: \"{claim.quote}\"", "",
                  "| variant | subject | N | values | test | p (Holm) | r [95% CI] | holds |",
                  "|---|---|---:|---|---|---|---|---|"]
        for r in rows:
            for t in r["tests"]:
                lines.append(f"| {r['variant']} " + paper_claims.claim_row(t))
    return "\n".join(lines) + "\n"


def write_ablation_report(out_dir: Path) -> Path:
    sweep = load_sweep(Path(out_dir))
    path = Path(out_dir) / "ablation.md"
    path.write_text(ablation_markdown(sweep))
    return path


def summary_block(text: str) -> str:
    """The summary block (markers included) of an ablation.md or of docs/fidelity.md; ValueError if absent."""
    m = re.search(re.escape(BEGIN) + r".*?" + re.escape(END), text, re.S)
    if not m:
        raise ValueError(f"no {BEGIN} ... {END} block")
    return m.group(0)


def sync_fidelity(ablation_md: Path, fidelity_md: Path) -> bool:
    """Copy ablation.md's summary block into docs/fidelity.md (between the same markers): the two documents
    then say the same about every switch. -> whether fidelity.md changed."""
    block = summary_block(Path(ablation_md).read_text())
    text = Path(fidelity_md).read_text()
    new = text.replace(summary_block(text), block)
    Path(fidelity_md).write_text(new)
    return new != text


# each claim's groups under the authors' profile, the corrected agents and (FLIPPED groups) every switch
# flipped alone from each side, 20 seeds per row (~2,550 CPU-s: ~21 min on an idle 2-core machine, docs/fidelity.md); its groups
# are variants of claims, so it writes its own report (ablation.md)
PRESET = register_preset(Preset("ablation", ablation_groups, seeds=SEEDS, episodes=70, own_switches=True,
                                report=write_ablation_report,
                                about="the paper's claims, authors' and corrected, switches flipped alone, 20 seeds "
                                      "(its own report: ablation.md)"))


if __name__ == "__main__":  # python -m experiment.ablation ABLATION_MD FIDELITY_MD: copy the summary
    import sys

    changed = sync_fidelity(Path(sys.argv[1]), Path(sys.argv[2]))
    print(f"{sys.argv[2]}: {'updated' if changed else 'already in sync'}")
