"""The training-job graph: order, failures, resume (`ropedyn.distributed.jobs`)."""

from __future__ import annotations

import pytest

from ropedyn.config import get_preset
from ropedyn.distributed.jobs import JobsFailed, TrainJob, check_graph, run_jobs


def _config(**overrides) -> dict:
    base = {"train.epochs_autoencoder": 1, "train.epochs_dynamics": 1, "train.epochs_joint": 1}
    return get_preset("tiny").with_overrides({**base, **overrides}).to_dict()


def _job(name, data, tmp_path, after=(), **overrides) -> TrainJob:
    return TrainJob(name, _config(**overrides), str(data), str(tmp_path / name), after)


def test_check_graph_names_what_is_wrong(tmp_path):
    a = _job("a", "d.h5", tmp_path)
    with pytest.raises(ValueError, match="'a' is used more than once"):
        check_graph([a, a])
    with pytest.raises(ValueError, match="same run folder"):
        check_graph([a, TrainJob("b", a.config, "d.h5", a.run_dir)])
    with pytest.raises(ValueError, match="comes after 'z', which is no job"):
        check_graph([_job("b", "d.h5", tmp_path, after=("z",))])
    with pytest.raises(ValueError, match="wait on each other"):
        check_graph([_job("a", "d.h5", tmp_path, ("b",)), _job("b", "d.h5", tmp_path, ("a",))])


def test_jobs_run_after_what_they_need_and_rerun_keeps_them(tiny_h5, tmp_path):
    ae = _job("ae", tiny_h5, tmp_path, **{"train.epochs_dynamics": 0})
    dyn = _job("dyn", tiny_h5, tmp_path, ("ae",), **{"train.init_autoencoder": ae.run_dir})
    lines: list[str] = []
    results = run_jobs([dyn, ae], workers=1, log=lines.append)  # listed out of order
    assert lines.index("train ae: started -> " + ae.run_dir) < lines.index(
        "train dyn: started -> " + dyn.run_dir
    )
    assert results["ae"].stages == {"autoencoder": 1}
    assert results["dyn"].stages == {"dynamics": 1}
    assert results["dyn"].epochs_now == 1 and results["dyn"].train_seconds > 0
    for job in (ae, dyn):  # each run ends with its mask threshold, as `ropedyn train` does
        assert (tmp_path / job.name / "calibration.json").is_file()
    again = run_jobs([ae, dyn], workers=1, log=lines.append)
    assert again["dyn"].epochs_now == 0 and again["dyn"].epochs == 1
    assert "train dyn: finished before, kept [2/2 done]" in lines


@pytest.mark.slow
def test_a_failed_job_stops_only_the_jobs_after_it(tiny_h5, tmp_path):
    bad = _job("bad", tmp_path / "missing.h5", tmp_path)
    after_bad = _job("after", tiny_h5, tmp_path, ("bad",))
    fine = _job("fine", tiny_h5, tmp_path)
    with pytest.raises(JobsFailed) as caught:
        run_jobs([bad, after_bad, fine], workers=2, log=lambda _: None)
    err = caught.value
    assert set(err.failed) == {"bad"} and "data file not found" in err.failed["bad"]
    assert err.skipped == ["after"]
    assert set(err.results) == {"fine"}
    assert not (tmp_path / "after").exists()


def test_workers_must_be_positive(tmp_path):
    with pytest.raises(ValueError, match="workers must be at least 1"):
        run_jobs([_job("a", "d.h5", tmp_path)], workers=0)
