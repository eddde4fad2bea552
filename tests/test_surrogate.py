"""The tabulated forward model (estimator.model.surrogate): evaluation and the disk cache."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from estimator.exceptions import ModelError
from estimator.model import surrogate
from estimator.model.bolt import BoltModel
from estimator.model.config import load_config
from estimator.model.surrogate import build_surrogate, cache_dir, cache_key

BOLT = "M12x140"  # the cheaper table of the two shipped bolts
SPLINE_RTOL = 1e-13  # numpy Horner evaluation against scipy's PPoly, same coefficients


def fresh_bolt(**boundary):
    cfg = load_config(BOLT)
    if boundary:
        cfg = dataclasses.replace(cfg, boundary=dataclasses.replace(cfg.boundary, **boundary))
    return BoltModel(cfg)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("BOLT_TENSION_CACHE", str(folder))
    return folder


@pytest.fixture(scope="module")
def table():
    return fresh_bolt().surrogate()


class TestEvaluate:
    def test_equals_scipy_spline_of_the_same_nodes(self, table):
        t = np.linspace(0.0, table.table_max_N, 777)
        u = np.maximum(np.sqrt(t / table.table_max_N), table.u_nodes[0])
        f_ref = CubicSpline(table.u_nodes, table.frequency_nodes_hz)(u).T
        z_ref = CubicSpline(table.u_nodes, table.zeta_f_nodes_hz)(u).T
        f, zeta = table.evaluate(t)
        np.testing.assert_allclose(f, f_ref, rtol=SPLINE_RTOL)
        np.testing.assert_allclose(zeta, z_ref / f_ref, rtol=SPLINE_RTOL)

    def test_shapes(self, table):
        f, zeta = table.evaluate(1e4)
        assert f.shape == zeta.shape == (table.n_modes,)
        f, zeta = table.evaluate(np.ones((3, 2)) * 1e4)
        assert f.shape == (table.n_modes, 3, 2)
        assert table.frequency_hz(np.array([1e3, 2e3]), mode=2).shape == (2,)

    def test_nodes_are_reproduced(self, table):
        t = table.u_nodes[1:] ** 2 * table.table_max_N
        np.testing.assert_allclose(table.evaluate(t)[0].T, table.frequency_nodes_hz[1:],
                                   rtol=1e-12)

    def test_derivative_against_central_difference(self, table):
        for tension in (1e3, 1.2e4, 3.5e4):
            h = 0.5
            fd = (table.frequency_hz(tension + h, 2) - table.frequency_hz(tension - h, 2)) / 2 / h
            assert table.dfrequency_dtension(tension, 2) == pytest.approx(fd, rel=1e-5)

    def test_outside_the_table(self, table):
        assert np.isnan(table.dfrequency_dtension(-1.0))
        assert np.all(np.isnan(table.evaluate(1.01 * table.table_max_N)[0]))

    @pytest.mark.parametrize("mode", [0, 99, 1.5])
    def test_bad_mode_is_a_model_error(self, table, mode):
        with pytest.raises(ModelError, match="mode"):
            table.frequency_hz(1e3, mode=mode)

    def test_to_pandas_in_kN(self, table):
        df = table.to_pandas()
        assert df["tension_kN"].iloc[-1] == pytest.approx(table.table_max_N / 1e3)
        assert f"damping_ratio_mode{table.n_modes}" in df.columns


class TestCacheKey:
    def test_same_config_same_key(self):
        assert cache_key(fresh_bolt()) == cache_key(fresh_bolt())

    def test_config_change_new_key(self):
        bolt = fresh_bolt()
        other = fresh_bolt(c1=bolt.config.boundary.c1 * 1.01)
        assert cache_key(bolt) != cache_key(other)
        assert cache_key(bolt, 2) != cache_key(bolt, 3)

    def test_code_change_new_key(self, monkeypatch):
        bolt = fresh_bolt()
        before = cache_key(bolt)
        monkeypatch.setattr(surrogate, "_code_version", lambda: "another")
        assert cache_key(bolt) != before

    def test_cache_dir_switch(self, monkeypatch, tmp_path):
        monkeypatch.setenv("BOLT_TENSION_CACHE", "off")
        assert cache_dir() is None
        monkeypatch.setenv("BOLT_TENSION_CACHE", str(tmp_path))
        assert cache_dir() == tmp_path


class TestDiskCache:
    def test_written_once_atomically_and_reused(self, cache, monkeypatch):
        a = build_surrogate(fresh_bolt())
        (path,) = cache.iterdir()  # no temporary file left beside it
        assert path.name == f"{BOLT}-{cache_key(fresh_bolt())}.npz"
        calls = []
        monkeypatch.setattr(surrogate, "_tabulate", lambda *a: calls.append(a))
        b = build_surrogate(fresh_bolt())
        assert calls == []
        np.testing.assert_array_equal(a.zeta_f_nodes_hz, b.zeta_f_nodes_hz)

    def test_corrupt_cache_is_rebuilt_with_a_debug_line(self, cache, caplog):
        a = build_surrogate(fresh_bolt())
        (path,) = cache.iterdir()
        path.write_bytes(b"PK\x03\x04 truncated")
        with caplog.at_level(logging.DEBUG, logger="estimator.model.surrogate"):
            b = build_surrogate(fresh_bolt())
        assert any("unreadable" in r.message and r.levelno == logging.DEBUG
                   for r in caplog.records)
        np.testing.assert_array_equal(a.frequency_nodes_hz, b.frequency_nodes_hz)
        assert build_surrogate(fresh_bolt()).u_nodes.size == a.u_nodes.size  # rewritten
        np.load(path)["key"]  # a valid file again

    def test_stale_key_inside_the_file_is_rebuilt(self, cache, caplog):
        a = build_surrogate(fresh_bolt())
        (path,) = cache.iterdir()
        with np.load(path) as data:
            arrays = {k: data[k] for k in ("u", "f", "z")}
        np.savez(path.with_suffix(""), key=np.array("0" * 24), **arrays)
        with caplog.at_level(logging.DEBUG, logger="estimator.model.surrogate"):
            b = build_surrogate(fresh_bolt())
        assert any("another config or code version" in r.message for r in caplog.records)
        np.testing.assert_array_equal(a.u_nodes, b.u_nodes)
        with np.load(path) as data:
            assert str(data["key"]) == cache_key(fresh_bolt())

    def test_bad_arrays_are_rebuilt(self, cache, caplog):
        build_surrogate(fresh_bolt())
        (path,) = cache.iterdir()
        with np.load(path) as data:
            key, u, f, z = (data[k] for k in ("key", "u", "f", "z"))
        np.savez(path.with_suffix(""), key=key, u=u[::-1], f=f, z=z)
        with caplog.at_level(logging.DEBUG, logger="estimator.model.surrogate"):
            build_surrogate(fresh_bolt())
        assert any("not finite and increasing" in r.message for r in caplog.records)

    def test_off_writes_nothing(self, cache, monkeypatch):
        build_surrogate(fresh_bolt(), disk_cache=False)
        assert not cache.exists()

    def test_read_only_cache_is_not_an_error(self, tmp_path, monkeypatch):
        blocker = tmp_path / "file"
        blocker.write_text("not a folder")
        monkeypatch.setenv("BOLT_TENSION_CACHE", str(blocker / "sub"))
        assert build_surrogate(fresh_bolt()).n_modes == fresh_bolt().config.n_modes

    def test_bad_n_modes(self):
        with pytest.raises(ModelError, match="n_modes"):
            build_surrogate(fresh_bolt(), 0)
