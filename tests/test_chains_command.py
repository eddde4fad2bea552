"""Tests of estimator.cli.chains_command: ``bolt-model chains`` (paper Section 5)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from estimator.cli import chains_command
from estimator.contact.backbone import small_amplitude_table
from estimator.contact.table import REPORTED_DIGITS, ChainTable, CouplingSweep, chain_table

#: The CLI on a small case: a 10 s record (the documented 60 s tables are the library's,
#: tests/test_contact_table.py and tests/test_make_section5_docs.py).
SHORT = ["--duration-s", "10"]


@pytest.fixture(scope="module")
def short_table() -> ChainTable:
    """What ``chains --chains 1 2 --duration-s 10`` computes, with the control run."""
    return chain_table((1, 2), preset="fig7", control=True, duration_s=10.0)


def _parse(argv):
    parser = argparse.ArgumentParser(prog="bolt-model")
    sub = parser.add_subparsers(dest="command")
    chains_command.add_parser(sub)
    return parser.parse_args(argv)


class TestCli:
    def test_json_is_the_library_table(self, capsys, short_table):
        args = _parse(["chains", "--chains", "2", "1", "--json", *SHORT])
        assert args.func(args) == 0
        out = json.loads(capsys.readouterr().out)
        assert [row["chains"] for row in out] == [1, 2]   # sorted
        limits = small_amplitude_table((1, 2), short_table.parameters)
        for row, expected, limit in zip(out, short_table.to_dict(), limits, strict=True):
            assert row.pop("small_amplitude") == limit.to_dict()
            assert row == expected
        assert set(out[0]["eq29"]) == {"k1", "k3"}
        assert set(out[0]["eq30"]) == {"k1", "k2", "k3"}
        assert out[0]["control_k3"]["eq29"] is not None

    @pytest.mark.slow
    def test_json_and_plot(self, capsys, tmp_path):
        args = _parse(["chains", "--chains", "1", "--json", "--plot", str(tmp_path), *SHORT])
        assert args.func(args) == 0
        out = json.loads(capsys.readouterr().out)
        assert out[0]["chains"] == 1
        for name in ("fig7a_spectra.png", "fig7b_eq29.png", "fig8_eq30.png",
                     "chains_k3_vs_coupling_fig7.png"):
            assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"

    def test_json_has_small_amplitude_limit(self, capsys):
        args = _parse(["chains", "--chains", "1", "--json", "--no-control",
                       "--impulse-scale", "0.1", *SHORT])
        assert args.func(args) == 0
        row = json.loads(capsys.readouterr().out)[0]
        assert row["small_amplitude"]["k3"] == pytest.approx(85.26, abs=0.01)
        assert row["fit_method"] == "consistent" and row["control_k3"]["eq29"] is None
        assert row["amplitude_m"] == pytest.approx(0.126, rel=0.05)   # scale 0.1: ~0.13 m
        args = _parse(["chains", "--chains", "1", "--json", "--no-control", "--fit", "plain",
                       *SHORT])
        assert args.func(args) == 0
        assert json.loads(capsys.readouterr().out)[0]["fit_method"] == "plain"

    def test_sweep(self, capsys, short_table):
        args = _parse(["chains", "--chains", "2", "1", "--sweep", "2500", "--json", *SHORT])
        assert args.func(args) == 0
        out = json.loads(capsys.readouterr().out)
        assert [row["k"] for row in out] == [2500.0]
        assert [c["chains"] for c in out[0]["chains"]] == [1, 2]   # sorted
        k3 = [abs(c["eq29"]["k3"]) for c in out[0]["chains"]]
        assert out[0]["falls_eq29"] == (k3[1] < k3[0]) and out[0]["falls_eq29"]
        # The library sorts by chain count too when judging the fall: the same k = 2500 N/m
        # fits (the default k and preset, without the control run), given in the order 2, 1.
        one, two = short_table.fits
        assert [abs(one.k3_eq29), abs(two.k3_eq29)] == k3
        sweep = CouplingSweep(coupling_N_per_m=np.array([2500.0]), chains=(2, 1),
                              tables=(ChainTable(fits=(two, one),
                                                 parameters=short_table.parameters),))
        assert sweep.monotone("k3_eq29").tolist() == [True]
        text = chains_command.format_sweep(sweep)
        assert "Eq29 falls" in text and f"{k3[1]:.{REPORTED_DIGITS}g}" in text

    def test_text_table(self, capsys, short_table):
        args = _parse(["chains", "--chains", "1", "2", *SHORT])
        assert args.func(args) == 0
        printed = capsys.readouterr().out
        limits = small_amplitude_table((1, 2), short_table.parameters)
        text = chains_command.format_table(short_table, limits)
        assert printed == text + "\n"
        assert "Eq29 k3" in text and "0.0158" in text and "ctrl k3" in text
        assert f"{short_table.fits[0].k3_eq29:.{REPORTED_DIGITS}g}" in text


class TestCliOptions:
    @pytest.mark.parametrize("argv, option", [(["--chains", "0"], "--chains"),
                                              (["--chains", "5"], "--chains"),
                                              (["--k", "-1"], "--k"),
                                              (["--k", "nan"], "--k"),
                                              (["--impulse-scale", "0"], "--impulse-scale"),
                                              (["--chains", "1", "1"], "--chains"),
                                              (["--k", "100", "--sweep", "200"], "--sweep"),
                                              (["--sweep", "-5"], "--sweep"),
                                              (["--duration-s", "1"], "--duration-s"),
                                              (["--duration-s", "inf"], "--duration-s")])
    def test_bad_options(self, argv, option):
        args = _parse(["chains", *argv])
        with pytest.raises(ValueError, match=option):
            chains_command.run(args)
