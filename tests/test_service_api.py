"""The estimation service through FastAPI's TestClient: every endpoint, every error status,
equality with ``estimate-tension --json`` and the batch CSV, checked zips, the token.

The numerical work runs in one thread (``workers=0``) and mostly with the grid inversion,
so this module stays fast; the real server with worker processes is tests/test_tension_server.py.
"""

from __future__ import annotations

import io
import json
import shutil
import time
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi.testclient import TestClient  # noqa: E402

from estimator.cli import estimate_tension  # noqa: E402
from estimator.service.app import Settings, create_app  # noqa: E402

SAMPLES = Path(__file__).resolve().parents[1] / "sample_signals" / "M12x260"
TRUE_KN = {"step_01.wav": 1.0, "step_02.wav": 3.0, "step_03.wav": 6.0, "step_05.wav": 15.0}
GRID = {"bolt": "M12x260", "inversion": "grid"}
JOB_WAIT_S = 120.0


def _client(tmp_path, **kw) -> TestClient:
    return TestClient(create_app(Settings(data_dir=tmp_path / "data", workers=0, **kw)))


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with _client(tmp_path_factory.mktemp("service")) as c:
        yield c


def _file(name, folder=SAMPLES):
    return ("files", (name, (folder / name).read_bytes(), "application/octet-stream"))


def _wait_job(client, job_id, headers=None) -> dict:
    deadline = time.monotonic() + JOB_WAIT_S
    while time.monotonic() < deadline:
        st = client.get(f"/v1/jobs/{job_id}", headers=headers).json()
        if st["status"] in ("done", "failed"):
            return st
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} still {st['status']} after {JOB_WAIT_S} s")


def _cli_json(capsys, monkeypatch, folder, args) -> object:
    monkeypatch.chdir(folder)
    capsys.readouterr()
    assert estimate_tension.main([*args, "--json", "--quiet"]) in (0, 1)
    return json.loads(capsys.readouterr().out)


class TestHealthAndBolts:
    def test_health(self, client):
        r = client.get("/v1/health")
        assert r.status_code == 200
        body = r.json()
        assert body["status"] == "ok"
        assert body["version"] == __import__("estimator").__version__

    def test_bolts_lists_shipped_and_data_dir_configs(self, tmp_path):
        from estimator.model.config import dump_config, load_config

        cfg = load_config("M12x140")
        extra = cfg.__class__(**{**cfg.__dict__, "name": "M12x140_site", "source": None})
        (tmp_path / "data" / "configs").mkdir(parents=True)
        dump_config(extra, tmp_path / "data" / "configs" / "site.yaml")
        (tmp_path / "data" / "configs" / "broken.yaml").write_text("name: [\n")
        with _client(tmp_path) as c:
            bolts = {b["name"]: b for b in c.get("/v1/bolts").json()}
        assert {"M12x140", "M12x260", "M12x140_site"} <= set(bolts)
        b = bolts["M12x260"]
        assert b["tension_range_kN"] == [0.0, 45.0]
        assert b["n_modes"] == 3 and b["synthetic"] is True and b["origin"] == "shipped"
        assert bolts["M12x140_site"]["origin"] == "data-dir"
        assert not any(k.startswith("_") for k in b)  # no server paths


class TestEstimate:
    def test_equals_cli_json_grid(self, client, capsys, monkeypatch):
        cli = _cli_json(capsys, monkeypatch, SAMPLES,
                        ["step_05.wav", "--bolt", "M12x260", "--inversion", "grid",
                         "--seed", "7"])
        r = client.post("/v1/estimate", data={**GRID, "seed": "7"},
                        files=[_file("step_05.wav")])
        assert r.status_code == 200, r.text
        assert r.json() == cli
        t = r.json()["tension_kN"]
        lo, hi = t["ci90"]
        assert lo < TRUE_KN["step_05.wav"] < hi  # SYNTHETIC sample made at 15 kN
        assert abs(t["median"] - TRUE_KN["step_05.wav"]) < 2 * t["std"]

    @pytest.mark.slow
    def test_equals_cli_json_emcee_with_options(self, client, capsys, monkeypatch):
        args = ["step_02.wav", "--bolt", "M12x260", "--inversion", "emcee", "--seed", "3",
                "--lowest-mode-only", "--prior-kN", "4", "2"]
        cli = _cli_json(capsys, monkeypatch, SAMPLES, args)
        r = client.post("/v1/estimate", data={"bolt": "M12x260", "inversion": "emcee",
                                              "seed": "3", "lowest_mode_only": "true",
                                              "prior_kN": "4 2"},
                        files=[_file("step_02.wav")])
        assert r.status_code == 200, r.text
        assert r.json() == cli
        assert r.json()["posterior"]["method"] == "emcee"
        assert len(r.json()["modes_used"]) == 1

    @pytest.mark.slow
    def test_sequence_true_is_tracked_in_order(self, client, capsys, monkeypatch):
        names = ["step_01.wav", "step_02.wav", "step_03.wav"]
        cli = _cli_json(capsys, monkeypatch, SAMPLES,
                        [*names, "--bolt", "M12x260", "--inversion", "grid"])
        r = client.post("/v1/estimate", data={**GRID, "sequence": "true"},
                        files=[_file(n) for n in names])
        assert r.status_code == 200, r.text
        body = r.json()
        assert body == cli
        assert [d["file"] for d in body] == names
        assert [d["step"] for d in body] == [1, 2, 3]
        tracked = [d["tracked_tension_kN"]["mean"] for d in body]
        assert tracked == sorted(tracked)  # monotone tightening prior
        for d in body:
            assert abs(d["tracked_tension_kN"]["mean"] - TRUE_KN[d["file"]]) < 1.5

    def test_several_files_without_sequence_are_independent(self, client):
        r = client.post("/v1/estimate", data=GRID,
                        files=[_file("step_01.wav"), _file("step_03.wav")])
        assert r.status_code == 200
        body = r.json()
        assert [d["file"] for d in body] == ["step_01.wav", "step_03.wav"]
        assert all("tracked_tension_kN" not in d and d["sequence"] is None for d in body)
        alone = client.post("/v1/estimate", data=GRID, files=[_file("step_03.wav")]).json()
        assert body[1] == alone  # independent: as if estimated on its own

    def test_one_bad_file_among_good_ones_keeps_the_good(self, client):
        r = client.post("/v1/estimate", data=GRID,
                        files=[_file("step_01.wav"), ("files", ("bad.wav", b"RIFF0000"))])
        assert r.status_code == 200
        good, bad = r.json()
        assert good["status"] != "error" and bad["status"] == "error"
        assert bad["error"].startswith("bad.wav")

    def test_uploaded_name_never_becomes_a_path(self, client, tmp_path):
        evil = "../../../../" + str(tmp_path / "owned.wav")
        r = client.post("/v1/estimate", data=GRID,
                        files=[("files", (evil, (SAMPLES / "step_05.wav").read_bytes()))])
        assert r.status_code == 200, r.text
        assert r.json()["file"] == "owned.wav"
        assert not (tmp_path / "owned.wav").exists()
        sha = client.get("/v1/results?limit=1").json()[0]["sha256"]
        data = client.app.state.service.store
        assert (data.inputs_dir / f"{sha}.wav").is_file()  # kept, content-addressed

    def test_error_names_the_upload_not_the_storage_path(self, client):
        r = client.post("/v1/estimate", data=GRID, files=[("files", ("tap.wav", b"garbage"))])
        assert r.status_code == 422
        err = r.json()["error"]
        assert err.startswith("tap.wav") and "inputs" not in err and "\n" not in err


class TestEstimateErrors:
    @pytest.mark.parametrize("content, fragment", [
        (b"", "empty"), (b"not a recording at all", "tap.wav"),
        (b"t,x\n0,1\n0.001,nan\n0.002,1\n", "tap.csv")])
    def test_bad_file_is_422(self, client, content, fragment):
        name = "tap.csv" if content.startswith(b"t,") else "tap.wav"
        r = client.post("/v1/estimate", data=GRID, files=[("files", (name, content))])
        assert r.status_code == 422
        assert fragment in r.json()["error"]

    def test_no_mode_in_band_is_422(self, client):
        import numpy as np

        from estimator.signal.recording import write_wav

        buf = io.BytesIO()
        t = np.arange(8000) / 8000.0
        path = Path(client.app.state.service.store.tmp_dir) / "tone.wav"
        write_wav(path, 0.5 * np.sin(2 * np.pi * 100.0 * t) * np.exp(-3 * t), 8000)
        buf.write(path.read_bytes())
        r = client.post("/v1/estimate", data=GRID, files=[("files", ("tone.wav", buf.getvalue()))])
        assert r.status_code == 422
        assert r.json()["error"].startswith("tone.wav")

    @pytest.mark.parametrize("data, field", [
        ({"inversion": "grid"}, "bolt"),
        ({**GRID, "method": "fft"}, "method"),
        ({**GRID, "inversion": "mcmc"}, "inversion"),
        ({**GRID, "seed": "x"}, "seed"),
        ({**GRID, "prior_kN": "5"}, "prior_kN"),
        ({**GRID, "prior_kN": "5 -1"}, "prior_kN"),
        ({**GRID, "increment_kN": "0"}, "increment_kN")])
    def test_bad_field_is_422_naming_it(self, client, data, field):
        r = client.post("/v1/estimate", data=data, files=[_file("step_05.wav")])
        assert r.status_code == 422
        assert f"'{field}'" in r.json()["error"]

    def test_missing_files_is_422(self, client):
        r = client.post("/v1/estimate", data=GRID)
        assert r.status_code == 422
        assert "'files'" in r.json()["error"]

    def test_unknown_bolt_is_404(self, client):
        r = client.post("/v1/estimate", data={"bolt": "M99x1"}, files=[_file("step_05.wav")])
        assert r.status_code == 404
        assert "M99x1" in r.json()["error"] and "M12x260" in r.json()["error"]

    def test_over_the_size_limit_is_413(self, tmp_path):
        with _client(tmp_path, max_upload_mb=0.05) as c:
            r = c.post("/v1/estimate", data=GRID,
                       files=[("files", ("big.wav", b"\0" * 2_000_000))])
            assert r.status_code == 413
            assert "limit" in r.json()["error"]
            # below the request limit but over the per-file limit of 50 kB
            r = c.post("/v1/estimate", data=GRID,
                       files=[("files", ("big.wav", b"\0" * 60_000))])
            assert r.status_code == 413
            assert r.json()["error"].startswith("big.wav")
            assert c.get("/v1/health").status_code == 200  # keeps serving

    def test_chunked_body_over_the_limit_is_413(self, tmp_path):
        boundary = "xyzBOUNDARY"
        head = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"bolt\"\r\n\r\n"
                f"M12x260\r\n--{boundary}\r\nContent-Disposition: form-data; name=\"files\"; "
                f"filename=\"big.wav\"\r\n\r\n").encode()

        def body():  # no Content-Length: the server counts the bytes as they arrive
            yield head
            for _ in range(40):
                yield b"\0" * 100_000
            yield f"\r\n--{boundary}--\r\n".encode()

        with _client(tmp_path, max_upload_mb=1.0) as c:
            r = c.post("/v1/estimate", content=body(),
                       headers={"Content-Type": f"multipart/form-data; boundary={boundary}"})
            assert r.status_code == 413
            assert "limit" in r.json()["error"]

    def test_full_queue_is_503_with_retry_after(self, tmp_path):
        with _client(tmp_path, queue_size=1, retry_after_s=7) as c:
            c.app.state.service.pending = 1  # one estimate in flight
            r = c.post("/v1/estimate", data=GRID, files=[_file("step_05.wav")])
            assert r.status_code == 503
            assert r.headers["retry-after"] == "7"
            assert "queue" in r.json()["error"]
            c.app.state.service.pending = 0
            assert c.post("/v1/estimate", data=GRID,
                          files=[_file("step_05.wav")]).status_code == 200

    def test_unknown_route_is_json_404(self, client):
        r = client.get("/v1/nothing")
        assert r.status_code == 404 and "error" in r.json()


class TestToken:
    def test_token_guards_everything_but_health_and_page(self, tmp_path):
        with _client(tmp_path, token="s3cret") as c:
            assert c.get("/v1/health").status_code == 200
            assert c.get("/").status_code == 200
            for path in ("/v1/bolts", "/v1/results", "/v1/jobs/abc"):
                r = c.get(path)
                assert r.status_code == 401, path
                assert r.headers["www-authenticate"] == "Bearer"
                assert "token" in r.json()["error"]
            r = c.post("/v1/estimate", data=GRID, files=[_file("step_05.wav")])
            assert r.status_code == 401
            bad = {"Authorization": "Bearer nope"}
            assert c.get("/v1/bolts", headers=bad).status_code == 401
            assert c.get("/v1/bolts", headers={"Authorization": "s3cret"}).status_code == 401
            good = {"Authorization": "Bearer s3cret"}
            assert c.get("/v1/bolts", headers=good).status_code == 200
            r = c.post("/v1/estimate", data=GRID, files=[_file("step_05.wav")], headers=good)
            assert r.status_code == 200


def _campaign(tmp_path, names=("step_01.wav", "step_02.wav", "step_03.wav")) -> Path:
    root = tmp_path / "campaign"
    folder = root / "M12x260"
    folder.mkdir(parents=True)
    for n in names:
        shutil.copy(SAMPLES / n, folder / n)
    (folder / "manifest.csv").write_text("file,step\n" + "".join(
        f"{n},{i + 1}\n" for i, n in enumerate(names)))
    return root


def _zip_of(root: Path) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(root.rglob("*")):
            zf.write(p, p.relative_to(root.parent).as_posix())
    return buf.getvalue()


class TestJobs:
    @pytest.mark.slow
    def test_zip_job_gives_the_batch_csv(self, client, tmp_path, monkeypatch, capsys):
        root = _campaign(tmp_path)
        r = client.post("/v1/jobs", data={"bolt": "M12x260"},
                        files=[("files", ("campaign.zip", _zip_of(root)))])
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
        assert r.headers["location"] == f"/v1/jobs/{job_id}"
        st = _wait_job(client, job_id)
        assert st["status"] == "done", st
        assert st["progress"] == {"done": 3, "total": 3}
        csv = client.get(f"/v1/jobs/{job_id}/results.csv")
        assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
        monkeypatch.chdir(tmp_path)
        out = tmp_path / "cli.csv"
        assert estimate_tension.main(["campaign", "--bolt", "M12x260", "--out", str(out),
                                      "--quiet"]) == 0
        capsys.readouterr()
        assert csv.text == out.read_text()
        stored = client.get("/v1/results?limit=3").json()
        assert {s["job_id"] for s in stored} == {job_id}
        assert sorted(s["name"] for s in stored) == [
            f"campaign/M12x260/step_0{i}.wav" for i in (1, 2, 3)]

    def test_files_job(self, client):
        r = client.post("/v1/jobs", data={**GRID, "sequence": "true"},
                        files=[_file("step_01.wav"), _file("step_02.wav")])
        assert r.status_code == 202
        st = _wait_job(client, r.json()["id"])
        assert st["status"] == "done"
        text = client.get(f"/v1/jobs/{st['id']}/results.csv").text
        header, *rows = text.strip().splitlines()
        assert header.startswith("file,") and len(rows) == 2
        assert rows[0].startswith("step_01.wav,files,1,")

    def test_job_whose_inputs_were_lost_fails_with_the_reason_at_start(self, tmp_path):
        from estimator.service.store import Store

        store = Store(tmp_path / "data")
        store.add_job("lost1", bolt="M12x260", options={"bolt_source": "M12x260"},
                      kind="files", inputs=[[str(tmp_path / "gone.wav"), "gone.wav", "0" * 64]],
                      total=1)
        store.set_job_status("lost1", "running")
        store.close()
        with _client(tmp_path) as c:
            st = c.get("/v1/jobs/lost1").json()
        assert st["status"] == "failed"
        assert "lost" in st["error"]

    def test_unknown_job_is_404(self, client):
        for path in ("/v1/jobs/0000", "/v1/jobs/0000/results.csv"):
            r = client.get(path)
            assert r.status_code == 404 and "0000" in r.json()["error"]

    def test_zip_bomb_is_413(self, tmp_path):
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("bomb/step_01.wav", b"\0" * 5_000_000)  # 5 MB -> about 5 kB
        assert len(buf.getvalue()) < 50_000
        with _client(tmp_path, max_unzipped_mb=1.0) as c:
            r = c.post("/v1/jobs", data=GRID, files=[("files", ("bomb.zip", buf.getvalue()))])
            assert r.status_code == 413
            assert "bomb.zip" in r.json()["error"] and "uncompressed" in r.json()["error"]
            assert not any((tmp_path / "data" / "jobs").iterdir())  # nothing left behind

    def test_too_many_members_is_413(self, tmp_path):
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            for i in range(30):
                zf.writestr(f"c/s{i}.wav", b"x")
        with _client(tmp_path, max_zip_members=20) as c:
            r = c.post("/v1/jobs", data=GRID, files=[("files", ("many.zip", buf.getvalue()))])
            assert r.status_code == 413 and "30 entries" in r.json()["error"]

    @pytest.mark.parametrize("member", ["../evil.wav", "/etc/evil.wav", "a/../../evil.wav",
                                        "C:/evil.wav"])
    def test_escaping_zip_is_rejected(self, client, tmp_path, member):
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr("ok/step_01.wav", (SAMPLES / "step_01.wav").read_bytes())
            zf.writestr(member, b"x")
        r = client.post("/v1/jobs", data=GRID, files=[("files", ("esc.zip", buf.getvalue()))])
        assert r.status_code == 400
        assert "escapes" in r.json()["error"]
        assert not (tmp_path.parent / "evil.wav").exists()

    def test_corrupt_zip_is_400(self, client):
        r = client.post("/v1/jobs", data=GRID,
                        files=[("files", ("c.zip", b"PK\x03\x04" + b"\0" * 100))])
        assert r.status_code == 400 and r.json()["error"].startswith("c.zip")


class TestResults:
    def test_list_filters_and_one_result(self, client):
        t0 = time.time()
        r = client.post("/v1/estimate", data=GRID, files=[_file("step_05.wav")])
        ids = [int(x) for x in r.headers["x-result-ids"].split(",")]
        newest = client.get("/v1/results?limit=1").json()
        assert [x["id"] for x in newest] == ids
        rec = newest[0]
        assert rec["name"] == "step_05.wav" and rec["bolt"] == "M12x260"
        assert rec["result"] == r.json()
        assert len(rec["sha256"]) == 64 and rec["options"]["inversion"] == "grid"
        assert rec["time"].endswith("Z")
        many = client.get("/v1/results?limit=1000").json()
        assert [x["id"] for x in many] == sorted((x["id"] for x in many), reverse=True)
        assert client.get("/v1/results?bolt=M12x140").json() == []
        since = client.get(f"/v1/results?since={t0 - 0.01}").json()
        assert ids[0] in [x["id"] for x in since]
        assert all(x["id"] >= ids[0] for x in since)
        assert client.get("/v1/results?since=2999-01-01T00:00:00Z").json() == []
        one = client.get(f"/v1/results/{ids[0]}").json()
        assert one["plot"]["band_hz"][0] < 898.98 < one["plot"]["band_hz"][1]
        modes = [m for m in one["plot"]["modes"] if m["bending_mode"] == 1]
        assert modes and modes[0]["frequency_hz"] == one["result"]["frequency_hz"]
        dens = one["plot"]["density"]
        peak = dens["tension_kN"][max(range(len(dens["density_per_kN"])),
                                      key=dens["density_per_kN"].__getitem__)]
        lo, hi = one["result"]["tension_kN"]["ci90"]
        assert lo < peak < hi
        step = dens["tension_kN"][1] - dens["tension_kN"][0]
        assert sum(dens["density_per_kN"]) * step == pytest.approx(1.0, rel=1e-3)
        spec = one["plot"]["spectrum"]
        assert len(spec["frequency_hz"]) == len(spec["db"]) <= 1300
        assert max(spec["db"]) == pytest.approx(0.0, abs=0.5)  # dB re max

    def test_bad_queries(self, client):
        assert client.get("/v1/results?limit=0").status_code == 422
        r = client.get("/v1/results?since=yesterday")
        assert r.status_code == 422 and "'since'" in r.json()["error"]
        r = client.get("/v1/results/999999")
        assert r.status_code == 404


class TestPageAndDocs:
    def test_page_has_the_selectors(self, client):
        html = client.get("/").text
        for sel in ('type="file"', 'name="bolt"', 'data-testid="estimate"',
                    'data-testid="tension"', 'data-testid="error"'):
            assert sel in html
        assert "http://" not in html and "https://" not in html  # offline: no CDN

    def test_docs_are_served_offline(self, client):
        html = client.get("/docs").text
        assert "/static/swagger-ui/swagger-ui-bundle.js" in html
        assert "cdn" not in html.lower()
        assert client.get("/static/swagger-ui/swagger-ui-bundle.js").status_code == 200
        spec = client.get("/openapi.json").json()
        assert {"/v1/health", "/v1/bolts", "/v1/estimate", "/v1/jobs", "/v1/jobs/{job_id}",
                "/v1/jobs/{job_id}/results.csv", "/v1/results"} <= set(spec["paths"])


@pytest.mark.slow
def test_job_on_a_dask_cluster_gives_the_same_csv(tmp_path, client):
    pytest.importorskip("distributed")
    files = [_file("step_01.wav"), _file("step_04.wav")]
    local = client.post("/v1/jobs", data=GRID, files=files)
    with _client(tmp_path, scheduler="local") as c:
        r = c.post("/v1/jobs", data=GRID, files=files)
        assert r.status_code == 202
        st = _wait_job(c, r.json()["id"])
        assert st["status"] == "done", st.get("error")
        dask_csv = c.get(f"/v1/jobs/{st['id']}/results.csv").text
    assert _wait_job(client, local.json()["id"])["status"] == "done"
    assert dask_csv == client.get(f"/v1/jobs/{local.json()['id']}/results.csv").text
