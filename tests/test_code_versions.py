"""A stage's format version follows its code: a change to the code is a reviewed decision."""

import pytest

from pipelines.stages.code_versions import REVIEWED, STAGE_CODE, _files, code_digest
from pipelines.stages.plan import VERSIONS


@pytest.mark.parametrize("stage", sorted(VERSIONS))
def test_the_code_of_each_stage_is_reviewed_at_its_version(stage):
    version, digest = REVIEWED[stage]
    now = code_digest(stage)
    assert (version, digest) == (VERSIONS[stage], now), (
        f"the code of {stage} changed since its format version was last reviewed: if the "
        f"same config now gives other artifacts, bump VERSIONS[{stage!r}] in "
        f"pipelines/stages/plan.py; then set REVIEWED[{stage!r}] = ({VERSIONS[stage]}, {now!r}) "
        "in pipelines/stages/code_versions.py"
    )


def test_every_listed_module_exists():
    for stage, entries in STAGE_CODE.items():
        assert _files(entries) and all(p.is_file() for p in _files(entries)), stage


def test_docstrings_and_comments_do_not_count_but_code_does(tmp_path, monkeypatch):
    import pipelines.stages.code_versions as cv

    (tmp_path / "m.py").write_text('"""Doc."""\nX = 1  # note\n')
    monkeypatch.setattr(cv, "PACKAGE", tmp_path)
    monkeypatch.setitem(cv.STAGE_CODE, "s", ("m.py",))
    before = cv.code_digest("s")
    (tmp_path / "m.py").write_text('"""Another doc."""\n\nX = 1\n')
    assert cv.code_digest("s") == before
    (tmp_path / "m.py").write_text('"""Doc."""\nX = 2\n')
    assert cv.code_digest("s") != before
