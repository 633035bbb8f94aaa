"""`vgpa compare`: two policies on the same scenes and trials, compared trial by trial.

A policy is `run:ID` (a trained run), `baseline:NAME` (direct, scripted-push, oracle),
`pretrained` (the shipped policy) or `eval:ID` (a finished evaluation, as it is). A side may
be several policies joined by commas, one run per seed: then the i-th of A is paired with the
i-th of B, the pairs pooled, and rliable's IQM of each side and the probability that A
improves on B are printed with their stratified-bootstrap intervals.

Examples:
    vgpa compare run:12 baseline:scripted-push --suite scenarios/val
    vgpa compare pretrained baseline:direct --suite scenarios/val --perception camera
    vgpa compare run:12 run:14 --suite scenarios/val --no-evaluate --json val-12-14.json
    vgpa compare eval:31 eval:40
    vgpa compare eval:53,eval:57,eval:60 eval:49,eval:56,eval:59 --db sqlite:///results/vgpa-results.db
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from vgpa_cli.cli._common import (
    DbOption, DetectorOption, PerceptionOption, ShiftOption, WorkersOption, check_perception,
    console, fail, is_tty,
)
from vgpa_cli.paths import check_out_file
from vgpa_cli.training.methods import BASELINE_NAMES

KINDS = ("run", "baseline", "eval")
PRETRAINED = "pretrained"
SYNTAX = (f"run:ID, baseline:NAME ({', '.join(BASELINE_NAMES)}), {PRETRAINED} or eval:ID")


@dataclass(frozen=True)
class Policy:
    """One side of a comparison as given on the command line."""

    spec: str
    kind: str
    """run, baseline, eval or pretrained."""
    value: str | int | None = None


def parse_policy(text: str) -> Policy:
    """`run:3`, `baseline:direct`, `pretrained`, `eval:12`; one line for anything else."""
    if text == PRETRAINED:
        return Policy(text, PRETRAINED)
    kind, sep, value = text.partition(":")
    if not sep or kind not in KINDS or not value:
        fail(f"'{text}' is not a policy: give {SYNTAX}")
    if kind == "baseline":
        return Policy(text, kind, value)
    if not value.isdigit():
        fail(f"'{text}': {kind}:ID takes a number")
    return Policy(text, kind, int(value))


def parse_side(text: str) -> list[Policy]:
    """One side: a policy, or several joined by commas (one run per seed:
    `run:3,run:4,run:5`); one line for a bad one or one named twice."""
    policies = [parse_policy(t.strip()) for t in text.split(",")]
    specs = [p.spec for p in policies]
    twice = next((x for x in specs if specs.count(x) > 1), None)
    if twice is not None:
        fail(f"'{twice}' is named twice in '{text}': each run of a side counts once")
    return policies


def find(store, policy: Policy, scenarios, suite: Path | None, trials: int, perception: str,
         detector: str, spec, evaluate: bool) -> int | None:
    """The finished evaluation of `policy` to use (eval:ID's own, or one of the same protocol:
    `protocol.finished_evaluations`), or None when it is to be run; a one-line error for a
    policy that cannot be compared — found for both sides before anything runs."""
    from vgpa_cli.evaluation.protocol import finished_evaluations, policy_target, target_key
    from vgpa_cli.suites import short, suite_hash

    if policy.kind == "eval":
        ev = store.get_evaluation(policy.value)
        if not ev.finished:
            fail(f"{policy.spec} is unfinished (killed half-way): only a finished evaluation "
                 "is compared")
        if scenarios is not None and ev.suite_hash != suite_hash(scenarios):
            fail(f"{policy.spec} is on suite {short(ev.suite_hash) or 'of unknown content'}, "
                 f"not on {suite} ({short(suite_hash(scenarios))})")
        return ev.id
    target = policy_target(store, baseline=policy.value if policy.kind == "baseline" else None,
                           run_id=policy.value if policy.kind == "run" else None,
                           pretrained=policy.kind == PRETRAINED)
    if policy.kind == "run" and target[1].status != "FINISHED":
        fail(f"{policy.spec} is {target[1].status}: only a finished run is compared")
    found = finished_evaluations(store, scenarios, trials, perception, detector, spec).get(
        target_key(target))
    if found is None and not evaluate:
        fail(f"{policy.spec} has no finished evaluation on {suite} ({perception}, {trials} "
             "trials/scene): drop --no-evaluate to run one")
    return found


def run_missing(store, policy: Policy, scenarios, suite: Path, trials: int, perception: str,
                detector: str, spec, workers: int = 0, purpose: str | None = None) -> int:
    """Evaluate `policy` by the protocol (`protocol.evaluate_missing`); its new id."""
    from vgpa_cli.evaluation.protocol import evaluate_missing

    which = {"run": {"run_ids": [policy.value]}, "baseline": {"baselines": [policy.value]},
             PRETRAINED: {"pretrained": True}}[policy.kind]
    (new,) = evaluate_missing(store, scenarios, str(suite), trials, perception,
                              detector=detector, progress=is_tty(), shift=spec,
                              workers=workers, purpose=purpose, **which)
    return new


def check_like(ev, policy: Policy, trials: int, perception: str, spec) -> None:
    """The side evaluated now must meet eval:ID's protocol: say so before it runs."""
    if (ev.perception, ev.trials_per_scene, ev.shift) != (perception, trials, spec.name):
        fail(f"{policy.spec} is {ev.perception}, {ev.trials_per_scene} trials/scene, shift "
             f"{ev.shift or 'none'}: give --perception {ev.perception} --trials "
             f"{ev.trials_per_scene}" + (f" --shift {ev.shift}" if ev.shift else "")
             + " to evaluate the other side the same way")


def compare_command(
    a: Annotated[str, typer.Argument(metavar="A", help=f"Policy A: {SYNTAX}; or several "
                                     "joined by commas, one run per seed.")],
    b: Annotated[str, typer.Argument(metavar="B", help="Policy B, the same way.")],
    suite: Annotated[Path | None, typer.Option(
        "--suite", help="Folder of scenario .json files both are evaluated on (required "
        "unless A and B are both eval:ID).")] = None,
    trials: Annotated[int, typer.Option("--trials", min=1, help="Trials per scene.")] = 3,
    perception: PerceptionOption = "state",
    detector: DetectorOption = "color",
    shift: ShiftOption = None,
    evaluate: Annotated[bool, typer.Option(
        "--evaluate/--no-evaluate", help="Evaluate a policy that has no finished evaluation "
        "of this suite (by content), perception, detector, shift and trials yet; with "
        "--no-evaluate that is an error.")] = True,
    purpose: Annotated[str | None, typer.Option(
        "--purpose", help="What the comparison is made to decide: stored with every "
        "evaluation it runs (a choice is a record), shown, and kept in --json. A choosing "
        "purpose ('choose …') refuses the held-out split, evaluated or recorded.")] = None,
    workers: WorkersOption = 0,
    json_out: Annotated[Path | None, typer.Option(
        "--json", help="Also write the comparison to this JSON file.")] = None,
    db: DbOption = None,
) -> None:
    """Compare two policies trial by trial on the same scenes and trials.

    Trial k of scene s is the same world and noise for every policy, so A and B are paired:
    per level and over all levels it prints both success rates, the paired difference A − B
    with its 95 % interval (Newcombe's square-and-add interval, its counts divided by the
    design effect of scene clustering, so three trials of one scene are not three
    independent pairs), the discordant trials (b: A harvests where B does not, c: the
    reverse), McNemar's exact p and the verdict: a difference only when the interval
    excludes 0 (and whether McNemar agrees at 0.05).

    A missing evaluation is run (reusing any finished one of the same policy, suite
    content, perception, detector, shift and trials); eval:ID takes one as it is, and both
    sides must then be on the same suite content, perception and shift.

    Over seeds: a side of several policies joined by commas (one run per seed). With as
    many on each side, the i-th of A is paired with the i-th of B and all pairs are pooled
    (each scene of each pair a cluster). With more than one on either side, rliable's
    interquartile mean (IQM) of each side and the probability of improvement P(A > B) are
    printed, levels as tasks, with rliable's stratified-bootstrap 95 % intervals (2000
    resamples, seed 0: the same figures every time).

    Example: vgpa compare run:12 baseline:scripted-push --suite scenarios/val

    Example: vgpa compare pretrained baseline:direct --suite scenarios/val --perception camera

    Example: vgpa compare run:12 run:14 --suite scenarios/val --no-evaluate --json val.json

    Example: vgpa compare eval:31 eval:40

    Example: vgpa compare run:1,run:2,run:3 run:4,run:5,run:6 --suite scenarios/val
    """
    from vgpa_cli.db.store import Store
    from vgpa_cli.evaluation.compare import (
        compare_seeds, compare_trials, pooled_pairs, verdict_line,
    )
    from vgpa_cli.evaluation.shifts import resolve_shift
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.suites import refuse_choice_on_held_out, refuse_choice_on_held_out_split

    sides = (parse_side(a), parse_side(b))
    policies = [p for side in sides for p in side]
    recorded = all(p.kind == "eval" for p in policies)
    check_perception(perception, detector)
    spec = resolve_shift(shift)
    if json_out is not None:
        check_out_file(json_out, "--json")
    if suite is None and not recorded:
        fail("--suite DIR is needed to evaluate a policy (only eval:ID against eval:ID "
             "goes without)")
    scenarios = load_suite(suite) if suite is not None else None
    if scenarios is not None:
        refuse_choice_on_held_out(scenarios, purpose)
    store = Store(db, create=not recorded)  # only reads then
    how = (scenarios, suite, trials, perception, detector, spec)
    found = [find(store, p, *how, evaluate) for p in policies]
    for p, f in zip(policies, found):  # a recorded side: its split is what is known of it
        if f is not None:
            ev = store.get_evaluation(f)
            refuse_choice_on_held_out_split(ev.suite_split, purpose, f"{p.spec} ({ev.method})")
    if None in found:  # what is evaluated now must meet every eval:ID's protocol
        for p, f in zip(policies, found):
            if p.kind == "eval":
                check_like(store.get_evaluation(f), p, trials, perception, spec)
    ids = []
    for p, f in zip(policies, found):
        if f is None:  # a later policy may be an earlier one, which has just been evaluated
            f = find(store, p, *how, evaluate)
        ids.append(f if f is not None else run_missing(store, p, *how, workers, purpose))
    reused = [f is not None for f in found]
    evs = [store.get_evaluation(i) for i in ids]
    frames = [store.trials_frame([i]) for i in ids]
    n_a = len(sides[0])
    labels = (a, b)
    doc: dict = {"purpose": purpose,
                 "evaluations": [_evaluation(ev, r) for ev, r in zip(evs, reused)]}
    if n_a == len(sides[1]):
        comparison = compare_trials(*pooled_pairs(frames[:n_a], frames[n_a:]), labels=labels) \
            if n_a > 1 else compare_trials(*frames, labels=labels)
        _print(comparison, evs, reused, purpose, policies, n_a)
        line = verdict_line(comparison)
        console.print(line, markup=False, highlight=False)
        doc.update(comparison.to_dict(), line=line, pooled=n_a > 1)
    else:
        _print(None, evs, reused, purpose, policies, n_a)
        console.print(f"not paired: {len(sides[0])} evaluations of A and {len(sides[1])} of "
                      "B (pooled pairs need as many of each)", markup=False, highlight=False)
    if len(policies) > 2:
        across = compare_seeds(frames[:n_a], frames[n_a:], labels)
        _print_across(across)
        doc["across_seeds"] = across.to_dict()
    if json_out is not None:
        json_out.write_text(json.dumps(doc, indent=2) + "\n")


def _evaluation(ev, reused: bool) -> dict:
    return {"id": ev.id, "method": ev.method, "run_id": ev.run_id, "suite": ev.suite,
            "suite_hash": ev.suite_hash, "perception": ev.perception, "detector": ev.detector,
            "shift": ev.shift, "calibrate": ev.calibrate,
            "trials_per_scene": ev.trials_per_scene, "reused": reused}


def _print(c, evs, reused: list[bool], purpose: str | None, policies: list[Policy],
           n_a: int) -> None:
    """Every evaluation used and, with `c`, both rows and the paired difference, the levels
    as columns (as Table I's); several evaluations a side are pooled pairs (the i-th of A
    with the i-th of B)."""
    from rich import box

    from vgpa_cli.suites import short

    ev = evs[0]
    how = ev.perception + (f", shift {ev.shift}" if ev.shift else "")
    n_b = len(policies) - n_a
    sides = (",".join(p.spec for p in policies[:n_a]), ",".join(p.spec for p in policies[n_a:]))
    console.print(f"{sides[0]} vs {sides[1]} on {ev.suite} ({short(ev.suite_hash)}, "
                  f"{how}, {ev.trials_per_scene} trial(s)/scene)"
                  + (f" — to decide: {purpose}" if purpose else ""), markup=False,
                  highlight=False)
    names = ["A"] if n_a == 1 else [f"A{i + 1}" for i in range(n_a)]
    names += ["B"] if n_b == 1 else [f"B{i + 1}" for i in range(n_b)]
    for side, p, e, old in zip(names, policies, evs, reused):
        console.print(f"{side} = {p.spec}: {e.method}, evaluation {e.id} "
                      f"({'reused' if old else 'new'})", markup=False, highlight=False)
    if c is None:
        return
    if n_a > 1:
        console.print(f"paired: A1 with B1, … A{n_a} with B{n_a}, all {n_a} pairs pooled "
                      "(each scene of each pair a cluster)", markup=False, highlight=False)
    table = Table(box=box.SIMPLE_HEAD, collapse_padding=True, pad_edge=False, show_edge=False,
                  caption="b: trials A harvests and B does not; c: the reverse. A difference "
                  "only when the 95 % interval excludes 0.")
    table.add_column("", no_wrap=True)
    for r in c.rows:
        table.add_column(r.level, justify="right", no_wrap=True)
    rows = [("A success %", lambda r: f"{100 * r.success_a:.1f}"),
            ("B success %", lambda r: f"{100 * r.success_b:.1f}"),
            ("trials, scenes", lambda r: f"{r.trials}, {r.scenes}"),
            ("A − B (points)", lambda r: f"{100 * r.difference:+.1f}"),
            ("95 % CI", lambda r: f"[{100 * r.low:+.1f}, {100 * r.high:+.1f}]"),
            ("b / c", lambda r: f"{r.a_wins} / {r.b_wins}"),
            ("McNemar p", lambda r: f"{r.mcnemar_p:.3g}"),
            ("scene deff", lambda r: f"{r.design_effect:.2f}"),
            ("verdict", lambda r: r.verdict),
            ("McNemar agrees", lambda r: "yes" if r.mcnemar_agrees else "no")]
    for i, (name, cell) in enumerate(rows):
        if i == 3:
            table.add_section()
        table.add_row(name, *(escape(cell(r)) for r in c.rows))
    console.print(table)


def _print_across(c) -> None:
    """rliable's IQM of each side and P(A > B), with their intervals."""
    def pct(e) -> str:
        return f"{100 * e.value:.1f} [{100 * e.low:.1f}, {100 * e.high:.1f}] %"

    p = c.improvement
    console.print(
        f"across seeds (rliable; tasks: {', '.join(c.tasks)}; stratified bootstrap, "
        f"{c.reps} resamples, seed {c.seed}, 95 %):\n"
        f"  IQM A ({c.runs[0]} runs) {pct(c.iqm_a)}\n"
        f"  IQM B ({c.runs[1]} runs) {pct(c.iqm_b)}\n"
        f"  probability of improvement P(A > B) {p.value:.2f} [{p.low:.2f}, {p.high:.2f}]",
        markup=False, highlight=False)
