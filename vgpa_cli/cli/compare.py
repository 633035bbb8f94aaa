"""`vgpa compare`: two policies on the same scenes and trials, compared trial by trial.

A policy is `run:ID` (a trained run), `baseline:NAME` (direct, scripted-push, oracle),
`pretrained` (the shipped policy) or `eval:ID` (a finished evaluation, as it is).

Examples:
    vgpa compare run:12 baseline:scripted-push --suite scenarios/val
    vgpa compare pretrained baseline:direct --suite scenarios/val --perception camera
    vgpa compare run:12 run:14 --suite scenarios/val --no-evaluate --json val-12-14.json
    vgpa compare eval:31 eval:40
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
    a: Annotated[str, typer.Argument(metavar="A", help=f"Policy A: {SYNTAX}.")],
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

    Example: vgpa compare run:12 baseline:scripted-push --suite scenarios/val

    Example: vgpa compare pretrained baseline:direct --suite scenarios/val --perception camera

    Example: vgpa compare run:12 run:14 --suite scenarios/val --no-evaluate --json val.json

    Example: vgpa compare eval:31 eval:40
    """
    from vgpa_cli.db.store import Store
    from vgpa_cli.evaluation.compare import compare_trials, verdict_line
    from vgpa_cli.evaluation.shifts import resolve_shift
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.suites import refuse_choice_on_held_out, refuse_choice_on_held_out_split

    pa, pb = parse_policy(a), parse_policy(b)
    check_perception(perception, detector)
    spec = resolve_shift(shift)
    if json_out is not None:
        check_out_file(json_out, "--json")
    if suite is None and not (pa.kind == pb.kind == "eval"):
        fail("--suite DIR is needed to evaluate a policy (only eval:ID against eval:ID "
             "goes without)")
    scenarios = load_suite(suite) if suite is not None else None
    if scenarios is not None:
        refuse_choice_on_held_out(scenarios, purpose)
    store = Store(db, create=not (pa.kind == pb.kind == "eval"))  # only reads then
    policies = (pa, pb)
    how = (scenarios, suite, trials, perception, detector, spec)
    found = [find(store, p, *how, evaluate) for p in policies]
    for p, f in zip(policies, found):  # a recorded side: its split is what is known of it
        if f is not None:
            ev = store.get_evaluation(f)
            refuse_choice_on_held_out_split(ev.suite_split, purpose, f"{p.spec} ({ev.method})")
    for p, f, other in zip(policies, found, found[::-1]):
        if p.kind == "eval" and other is None:
            check_like(store.get_evaluation(f), p, trials, perception, spec)
    ids = []
    for p, f in zip(policies, found):
        if f is None:  # B may be A, which has just been evaluated
            f = find(store, p, *how, evaluate)
        ids.append(f if f is not None else run_missing(store, p, *how, workers, purpose))
    reused = [f is not None for f in found]
    evs = [store.get_evaluation(i) for i in ids]
    comparison = compare_trials(*(store.trials_frame([i]) for i in ids),
                                labels=(pa.spec, pb.spec))
    _print(comparison, evs, reused, purpose)
    line = verdict_line(comparison)
    console.print(line, markup=False, highlight=False)
    if json_out is not None:
        doc = {**comparison.to_dict(), "purpose": purpose, "line": line,
               "evaluations": [_evaluation(ev, r) for ev, r in zip(evs, reused)]}
        json_out.write_text(json.dumps(doc, indent=2) + "\n")


def _evaluation(ev, reused: bool) -> dict:
    return {"id": ev.id, "method": ev.method, "run_id": ev.run_id, "suite": ev.suite,
            "suite_hash": ev.suite_hash, "perception": ev.perception, "detector": ev.detector,
            "shift": ev.shift, "calibrate": ev.calibrate,
            "trials_per_scene": ev.trials_per_scene, "reused": reused}


def _print(c, evs, reused: list[bool], purpose: str | None) -> None:
    """Both rows and the paired difference, the levels as columns (as Table I's)."""
    from rich import box

    from vgpa_cli.suites import short

    ev = evs[0]
    how = ev.perception + (f", shift {ev.shift}" if ev.shift else "")
    console.print(f"{c.labels[0]} vs {c.labels[1]} on {ev.suite} ({short(ev.suite_hash)}, "
                  f"{how}, {ev.trials_per_scene} trial(s)/scene)"
                  + (f" — to decide: {purpose}" if purpose else ""), markup=False,
                  highlight=False)
    for side, label, e, old in zip("AB", c.labels, evs, reused):
        console.print(f"{side} = {label}: {e.method}, evaluation {e.id} "
                      f"({'reused' if old else 'new'})", markup=False, highlight=False)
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
