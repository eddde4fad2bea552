"""estimator.service.store: the service's SQLite results and jobs, directly (no server)."""

from __future__ import annotations

import pytest

from estimator.exceptions import ArgumentError
from estimator.service.store import JOB_STATES, Store, set_job_progress


@pytest.fixture
def store(tmp_path):
    s = Store(tmp_path / "data")
    yield s
    s.close()


def row(name, status="ok", check="ok", tension_kN=15.0):
    """One stored row as the engine makes it (the file's JSON object, tension in kN)."""
    return {"sha256": f"{name}-sha", "name": name, "plot": {"db": [1.0]},
            "result": {"file": name, "status": status, "tension_kN": {"median": tension_kN},
                       "model_check": {"status": check}}}


class TestResults:
    def test_folders_and_content_addressed_inputs(self, store, tmp_path):
        for d in (store.inputs_dir, store.jobs_dir, store.configs_dir, store.tmp_dir):
            assert d.is_dir() and d.parent == (tmp_path / "data").resolve()
        assert store.input_path("ab12", ".wav") == store.inputs_dir / "ab12.wav"
        store.add_input("ab12", 100, ".wav")
        store.add_input("ab12", 100, ".wav")  # the same content is recorded once

    def test_add_list_get(self, store):
        ids = store.add_results([row("a.wav"), row("b.wav", "error", None)], bolt="M12x260",
                                options={"seed": 0})
        store.add_results([row("c.wav", tension_kN=30.0)], bolt="M12x140", options={})
        assert len(ids) == 2 and ids[1] == ids[0] + 1
        assert store.count_results() == 3
        newest = store.list_results()
        assert [r["name"] for r in newest] == ["c.wav", "b.wav", "a.wav"]
        assert "plot" not in newest[0]
        only = store.list_results(bolt="M12x260", limit=1)
        assert [(r["name"], r["status"], r["model_check"]) for r in only] == \
            [("b.wav", "error", None)]
        one = store.get_result(ids[0])
        assert one["result"]["tension_kN"]["median"] == 15.0 and one["plot"] == {"db": [1.0]}
        assert one["options"] == {"seed": 0} and one["time"].endswith("Z")
        assert store.get_result(9999) is None

    def test_since_filters_by_time(self, store):
        store.add_results([row("a.wav")], bolt="M12x260", options={})
        assert store.list_results(since=0.0) != []
        assert store.list_results(since=4e9) == []  # year 2096


class TestJobs:
    def test_life_cycle(self, store):
        store.add_job("j1", bolt="M12x260", options={}, kind="files",
                      inputs=[["p", "a.wav", "sha"]], total=1)
        job = store.job("j1")
        assert (job["status"], job["done"], job["total"], job["kind"]) == ("queued", 0, 1,
                                                                           "files")
        assert store.unfinished_jobs() == ["j1"]
        set_job_progress(store.db_path, "j1", 1, 1)  # the worker's own connection
        assert store.job("j1")["status"] == "running"
        store.add_results([row("a.wav")], bolt="M12x260", options={}, job_id="j1")
        store.delete_job_results("j1")
        assert store.count_results() == 0
        store.set_job_status("j1", "done", None, done=1)
        assert store.job("j1")["status"] == "done" and store.unfinished_jobs() == []
        assert store.job("nope") is None

    def test_failed_job_keeps_its_reason(self, store):
        store.add_job("j2", bolt="M12x260", options={}, kind="zip", inputs=[], total=3)
        store.set_job_status("j2", "failed", "the job's stored inputs were lost")
        assert store.job("j2")["error"] == "the job's stored inputs were lost"

    def test_unknown_status_is_refused(self, store):
        assert "done" in JOB_STATES
        with pytest.raises(ArgumentError, match="job status must be one of"):
            store.set_job_status("j1", "finished")

    def test_reopening_keeps_everything(self, tmp_path):
        first = Store(tmp_path / "d")
        first.add_job("j3", bolt="M12x260", options={"seed": 1}, kind="files", inputs=[],
                      total=0)
        first.close()
        again = Store(tmp_path / "d")
        try:
            assert again.job("j3")["options"] == {"seed": 1}
        finally:
            again.close()
