"""The CLI: global options on either side of the command; one-line errors for the user's mistakes
only, a bug keeps its traceback."""

import errno

import pytest
from click.testing import CliRunner

import pipelines.stages.verify as verify
from pipelines.config import ConfigError
from pipelines.errors import ReachnavError
from pipelines.store import StoreError
from reachnav_cli.main import cli


def _invoke(tmp_path, monkeypatch, error: BaseException):
    def run(session, force=False):
        raise error
        yield  # a generator, as the stages are

    monkeypatch.setattr(verify, "run", run)
    return CliRunner().invoke(
        cli, ["--config", "tests/data/tiny.yaml", "--workspace", str(tmp_path), "verify"]
    )


@pytest.mark.parametrize(
    "error",
    [
        ConfigError("tiny.yaml: train.epochs: expected an integer"),
        StoreError("ws/train/abc: damaged manifest"),
    ],
)
def test_a_user_error_is_one_line(tmp_path, monkeypatch, error):
    assert isinstance(error, ReachnavError)
    result = _invoke(tmp_path, monkeypatch, error)
    assert result.exit_code == 2
    assert result.output == f"reachnav: error: {error}\n"


def test_an_os_error_says_what_failed_and_where(tmp_path, monkeypatch):
    error = OSError(errno.ENOSPC, "No space left on device", "/ws/generate/abc/units/s0.partial")
    result = _invoke(tmp_path, monkeypatch, error)
    assert result.exit_code == 2
    assert result.output == (
        "reachnav: error: verify: No space left on device: /ws/generate/abc/units/s0.partial\n"
    )


@pytest.mark.parametrize("bug", [ValueError("bad shape"), KeyError("x"), ZeroDivisionError()])
def test_a_bug_is_not_dressed_as_a_user_error(tmp_path, monkeypatch, bug):
    result = _invoke(tmp_path, monkeypatch, bug)
    assert result.exception is bug  # raised on to the interpreter: its traceback shows
    assert "reachnav: error" not in result.output


def test_global_options_work_after_the_command_too(tmp_path):
    opts = [
        "--config",
        "tests/data/tiny.yaml",
        "--workspace",
        str(tmp_path),
        "--set",
        "train.epochs=3",
    ]
    before = CliRunner().invoke(cli, opts + ["status"])
    after = CliRunner().invoke(cli, ["status"] + opts)
    split = CliRunner().invoke(cli, opts[:4] + ["status"] + opts[4:])
    assert before.exit_code == after.exit_code == split.exit_code == 0
    assert before.output == after.output == split.output and "missing" in before.output
    other = CliRunner().invoke(cli, opts + ["status", "--set", "train.epochs=4"])
    assert other.output != before.output  # the later --set wins
