"""Planning every candidate model on the same trials, for `ropedyn reproduce` (its plan stage)
and the planning study (`studies/planning/planning.py`).

The trials (one-step goals and goals k actions away) are chosen once from the study's seed, the
model-free references (ground truth, the mean of random on-rope actions, no-op) run once on
them, then each candidate plans exactly those trials (`protocol.run_model`), so that candidates
differ only in what is compared. Each candidate's entry is written to OUT/LABEL.json as soon as
it finishes and read back when it exists, so an interrupted call resumes.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from ropedyn.atomic import write_json_atomic
from ropedyn.machine import machine_info
from ropedyn.planning import report
from ropedyn.planning.protocol import PlanStudy, StudyResult, choose_trials, run_model


def plan_each(
    study: PlanStudy,
    data,
    data_path: str | Path,
    candidates: dict[str, tuple[str, dict]],
    out: str | Path,
    log=print,
) -> tuple[dict, dict[str, dict]]:
    """Plan every candidate on the same trials; returns (OUT/baselines.json's tree, label ->
    the candidate's entry).

    candidates: label -> (run folder or 'pretrained:NAME', PlanStudy fields to change for it,
    e.g. {"cost": "bce", "horizon": 2}; "goals": False plans the one-step trials only). The
    references run once, each candidate's entry is written to OUT/LABEL.json as soon as it is
    done and read back instead of planned again when it exists; a candidate cut short keeps
    its finished trials in OUT/.trials/ (`ropedyn.planning.journal`) for the next call."""
    from ropedyn.planning.closed_loop import ClosedLoop
    from ropedyn.planning.journal import FOLDER, Journal, planner_key
    from ropedyn.planning.protocol import run_references
    from ropedyn.sim.config import SimConfig
    from ropedyn.sim.rope import RopeSim
    from ropedyn.training.run import data_fingerprint, load_run

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    refs_path = out / "baselines.json"
    kept = {label: _read_entry(out / f"{label}.json") for label in candidates}
    refs = _read_entry(refs_path)
    if refs is not None and all(entry is not None for entry in kept.values()):
        log("plan: every candidate was planned before, kept")
        return refs, kept
    frames, starts = choose_trials(study, data)
    result = StudyResult(study, frames, starts, data.episode_of_frame())
    loop = ClosedLoop(RopeSim(SimConfig.from_dict(data.settings["sim"])))
    run_dirs = {label: run_dir for label, (run_dir, _) in candidates.items()}
    journal = Journal(out / FOLDER)  # each finished trial of a candidate being planned
    sha = data_fingerprint(data_path)["data_sha256"]
    start = time.perf_counter()
    log("plan: references (ground truth, random, no-op) on every trial ...")
    kept_refs = journal.scope("references", planner_key(study, sha, planner="references"))
    run_references(result, data, loop, kept_refs)
    refs = {
        "baselines": report.baselines_summary(result, data),
        "settings": report.settings(result, data_path, run_dirs, "best"),
        "seconds": time.perf_counter() - start,
        "machine": machine_info(),
    }
    write_json_atomic(refs_path, refs)
    kept_refs.remove()  # written
    summaries = {}
    for label, (run_dir, changes) in candidates.items():
        path = out / f"{label}.json"
        if kept[label] is not None:
            summaries[label] = kept[label]
            log(f"plan {label}: done before, kept")
            continue
        if path.exists():
            log(f"plan {label}: {path} cannot be read as a planned run; planning it again")
        log(f"plan {label}: planning ...")
        changes = dict(changes)
        with_goals = changes.pop("goals", True)
        model, config = load_run(run_dir, "best", "cpu")
        combo = dataclasses.replace(
            result,
            study=dataclasses.replace(study, **changes),
            goal_frames=result.goal_frames if with_goals else {},
            runs={},
        )
        t0 = time.perf_counter()
        scope = journal.scope(label, planner_key(combo.study, sha, run_dir))
        if scope.kept:
            trials = f"{scope.kept} trial{'s' * (scope.kept != 1)}"
            log(f"plan {label}: {trials} kept from an earlier call")
        combo.runs[label] = run_model(combo, data, model, loop, scope)
        entry = report.run_summary(combo, label, run_dir, config)
        entry.update(seconds=time.perf_counter() - t0, machine=machine_info(), **changes)
        write_json_atomic(path, entry)
        scope.remove()  # written: its kept trials have served
        summaries[label] = entry
        log(f"plan {label}: {entry['seconds']:.0f} s")
    return refs, summaries


def _read_entry(path: Path) -> dict | None:
    """A planned run's (or the references') kept entry, or None when it is missing or cannot
    be read as one (damaged, cut, not an object): that entry is planned again."""
    try:
        entry = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return entry if isinstance(entry, dict) else None
