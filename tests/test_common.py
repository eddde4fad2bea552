"""The CLI toolkit (estimator.cli.common): progress bar, errors, exit codes, logging."""

from __future__ import annotations


class TestProgress:
    def test_bar_draws_and_yields_everything(self):
        import io

        from estimator.cli.common import progress

        buf = io.StringIO()
        got = list(progress(iter(range(25)), total=25, label="x", stream=buf))
        assert got == list(range(25))
        lines = buf.getvalue().splitlines()
        assert 10 <= len(lines) <= 13 and lines[-1].endswith("25/25")

    def test_disabled_and_empty(self):
        import io

        from estimator.cli.common import progress

        buf = io.StringIO()
        assert list(progress([1, 2], enabled=False, stream=buf)) == [1, 2]
        assert list(progress([], stream=buf)) == [] and buf.getvalue() == ""


class TestRunMain:
    def _run(self, body, argv, capsys):
        from estimator.cli.common import run_main

        code = run_main("prog", body, argv)
        return code, capsys.readouterr().err

    def test_ok_returns_the_body_code(self, capsys):
        assert self._run(lambda argv: 0, [], capsys) == (0, "")

    def test_usage_error_exits_2(self, capsys):
        from estimator.cli.common import UsageError

        def body(argv):
            raise UsageError("bad flag")

        assert self._run(body, [], capsys) == (2, "prog: usage error: bad flag\n")

    def test_project_error_is_one_line_exit_1(self, capsys):
        from estimator.exceptions import ConfigError

        def body(argv):
            raise ConfigError("a.yaml: field 'x'\n  must be > 0")

        assert self._run(body, [], capsys) == (1, "prog: error: a.yaml: field 'x' must be > 0\n")

    def test_os_error_names_the_file(self, capsys):
        def body(argv):
            open("/nonexistent/folder/x.wav")

        code, err = self._run(body, [], capsys)
        assert code == 1 and "/nonexistent/folder/x.wav" in err and "Traceback" not in err

    def test_debug_reraises(self):
        import pytest

        from estimator.cli.common import run_main
        from estimator.exceptions import ModelError

        def body(argv):
            raise ModelError("boom")

        with pytest.raises(ModelError, match="boom"):
            run_main("prog", body, ["--debug"])


class TestOptions:
    def _parser(self, required=True):
        from estimator.cli.common import (
            ArgumentParser,
            add_bolt_options,
            add_common_options,
            add_parallel_options,
        )

        p = ArgumentParser(prog="x")
        add_bolt_options(p, required=required)
        add_parallel_options(p)
        add_common_options(p)
        return p

    def test_bolt_source(self, tmp_path):
        import os

        from estimator.cli.common import bolt_source

        assert bolt_source(self._parser().parse_args(["--bolt", "M12x260"])) == "M12x260"
        cfg = tmp_path / "b.yaml"
        args = self._parser().parse_args(["--config", str(cfg)])
        assert bolt_source(args) == os.path.abspath(cfg)
        assert bolt_source(self._parser(required=False).parse_args([])) is None

    def test_bolt_source_errors(self):
        import pytest

        from estimator.cli.common import UsageError, bolt_source

        with pytest.raises(UsageError, match="not both"):
            bolt_source(self._parser().parse_args(["--bolt", "a", "--config", "b"]))
        with pytest.raises(UsageError, match="required"):
            bolt_source(self._parser().parse_args([]))

    def test_parallel_defaults_and_bad_usage(self):
        import pytest

        from estimator.cli.common import UsageError

        args = self._parser().parse_args(["--scheduler", "local"])
        assert args.jobs is None and args.scheduler == "local" and not args.debug
        with pytest.raises(UsageError, match="invalid int"):
            self._parser().parse_args(["--jobs", "two"])
