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
