"""When a metrics.json may be kept instead of evaluating again (`protocol.fresh_metrics`)."""

import shutil

import pytest

from ropedyn.evaluation.protocol import EvaluationSettings, evaluate_run_folders, fresh_metrics
from ropedyn.results import MANIFEST


def test_kept_only_for_the_same_runs_data_and_settings(tmp_path, tiny_runs, camera_rope_file):
    runs = {"lld": tiny_runs[0]}
    settings = EvaluationSettings(3, "all", max_windows=2)
    out = tmp_path / "eval"
    written = evaluate_run_folders(runs, camera_rope_file, out, settings)
    assert written["data"]["sha256"] and written["data"]["bytes"] > 0
    assert fresh_metrics(out, runs, camera_rope_file, settings) == written
    # another data file, even under the same name: evaluated again
    other = tmp_path / "other.h5"
    shutil.copy(camera_rope_file, other)
    with open(other, "ab") as fh:
        fh.write(b"\0")
    assert fresh_metrics(out, runs, other, settings) is None
    # other settings, other runs
    assert fresh_metrics(out, runs, camera_rope_file, EvaluationSettings(3, "all")) is None
    assert fresh_metrics(out, {"global": tiny_runs[1]}, camera_rope_file, settings) is None


def test_a_cut_or_empty_file_is_redone_not_an_error(tmp_path, tiny_runs):
    """A sweep killed while metrics.json was written once failed on every rerun."""
    runs = {"lld": tiny_runs[0]}
    out = tmp_path / "eval"
    out.mkdir()
    for text in ('{"runs": {"lld"', "", "{}", "[]", "\xff"):
        (out / "metrics.json").write_text(text, errors="surrogateescape")
        assert fresh_metrics(out, runs) is None


@pytest.mark.slow
def test_a_set_that_is_mixed_or_has_no_record_is_redone(tmp_path, tiny_runs, camera_rope_file):
    """A kill while a set was published leaves no record; a file changed since is not the
    set's: either way the evaluation is not kept, even when metrics.json itself reads well."""
    runs = {"lld": tiny_runs[0]}
    settings = EvaluationSettings(3, "all", max_windows=2)
    out = tmp_path / "eval"
    evaluate_run_folders(runs, camera_rope_file, out, settings)
    assert fresh_metrics(out, runs, camera_rope_file, settings) is not None
    (out / "metrics.csv").write_text("run,step\n")  # an older set's file beside the new json
    assert fresh_metrics(out, runs, camera_rope_file, settings) is None
    evaluate_run_folders(runs, camera_rope_file, out, settings)
    (out / MANIFEST).unlink()
    assert fresh_metrics(out, runs, camera_rope_file, settings) is None


def test_each_run_is_kept_and_only_a_new_or_changed_one_is_evaluated_again(
    tmp_path, tiny_runs, camera_rope_file, monkeypatch
):
    """OUT/.per-run/ keeps each run's results: evaluating a set with one run more computes that
    run alone and writes what a fresh evaluation of the whole set writes ("vs_first" too, as
    the first run's scores are kept); new weights, another threshold or a damaged file are
    evaluated again; what an evaluation did not use is removed."""
    import json
    import os

    from ropedyn.evaluation import protocol

    computed: list[str] = []
    entry = protocol.model_entry

    def counted(model, *args, **kwargs):
        computed.append(type(model).__name__)
        return entry(model, *args, **kwargs)

    monkeypatch.setattr(protocol, "model_entry", counted)
    lld, glob = tiny_runs
    settings = EvaluationSettings(3, "all", max_windows=3)
    out = tmp_path / "eval"
    evaluate_run_folders({"global": glob}, camera_rope_file, out, settings)
    assert len(computed) == 1 and len(list((out / protocol.KEPT).glob("*.npz"))) == 1
    computed.clear()
    both = {"global": glob, "lld": lld}  # the kept run first: lld's vs_first needs its scores
    kept = evaluate_run_folders(both, camera_rope_file, out, settings)
    assert len(computed) == 1  # lld only
    fresh = evaluate_run_folders(both, camera_rope_file, tmp_path / "fresh", settings)
    assert json.dumps(kept) == json.dumps(fresh)
    assert (out / "metrics.json").read_text() == (tmp_path / "fresh" / "metrics.json").read_text()
    computed.clear()
    changed = {"max_windows": 3, "threshold": 0.4}
    best = lld / "checkpoints" / "best.pt"
    os.utime(best, ns=(best.stat().st_atime_ns, best.stat().st_mtime_ns + 1_000_000))
    evaluate_run_folders(both, camera_rope_file, out, settings)
    assert len(computed) == 1  # lld's weights are newer: evaluated again
    computed.clear()
    evaluate_run_folders(both, camera_rope_file, out, EvaluationSettings(3, "all", **changed))
    assert len(computed) == 2  # another threshold for both
    assert len(list((out / protocol.KEPT).glob("*.npz"))) == 2  # the others' files removed
    computed.clear()
    for path in (out / protocol.KEPT).glob("global-*.npz"):
        path.write_bytes(b"cut")
    evaluate_run_folders(both, camera_rope_file, out, EvaluationSettings(3, "all", **changed))
    assert len(computed) == 1  # the damaged one, not an error
    computed.clear()
    import ropedyn.training.run as run

    monkeypatch.setattr(run, "code_fingerprint", lambda: "other code")
    evaluate_run_folders(both, camera_rope_file, out, EvaluationSettings(3, "all", **changed))
    assert len(computed) == 2  # results of other code are never reused
