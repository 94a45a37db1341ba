"""The artifact store: keys, atomic units and manifests, the lock, status."""

import json

import pytest

from pipelines.config import load_config
from pipelines.stages.units import Unit, run_calls, run_units
from pipelines.store import Store, StoreError, stage_key


def test_key_follows_semantics_not_workers():
    base = {"alpha": 30.0, "experts": ["reachability"]}
    assert stage_key("generate", base, {"values": "abc"}, 1) == stage_key(
        "generate", dict(reversed(list(base.items()))), {"values": "abc"}, 1
    )
    assert stage_key("generate", {**base, "alpha": 10.0}, {"values": "abc"}, 1) != stage_key(
        "generate", base, {"values": "abc"}, 1
    )
    assert stage_key("generate", base, {"values": "abd"}, 1) != stage_key(
        "generate", base, {"values": "abc"}, 1
    )
    assert stage_key("generate", base, {}, 2) != stage_key("generate", base, {}, 1)


def test_a_training_setting_changes_only_downstream_keys(tmp_path):
    # --workers is a CLI option outside the config, so no key can see it; epochs is semantic
    from pipelines.stages.plan import make_plan

    cfg = load_config()
    a = make_plan(cfg, Store(tmp_path), {"b": "1"})
    cfg2 = load_config(None, ["train.epochs=99"])
    b = make_plan(cfg2, Store(tmp_path), {"b": "1"})
    assert a.values == b.values and a.generate == b.generate
    assert a.train != b.train and a.evaluate.key != b.evaluate.key  # downstream keys follow


def write_number(path, value):
    (path / "value.txt").write_text(str(value))
    return {"value": value}


def explode(path, value):
    (path / "half.txt").write_text("half")
    raise RuntimeError("killed mid-unit")


def test_units_commit_by_rename_and_resume(tmp_path):
    art = Store(tmp_path).artifact("generate", {"a": 1}, {}, 1)
    units = [Unit(f"u{i}", {"value": i}) for i in range(3)]
    with art.lock():
        with pytest.raises(RuntimeError):
            run_units(explode, art, units[:1], progress=False)
        assert not art.unit_done("u0") and not list(art.path.rglob("*.partial"))
        first = run_units(write_number, art, units[:2], progress=False)
        assert (first.done, first.skipped) == (2, 0)
        again = run_units(write_number, art, units, progress=False)
    assert (again.done, again.skipped) == (1, 2)
    assert again.results["u0"]["value"] == 0 and again.results["u2"]["value"] == 2
    assert (art.unit_path("u1") / "value.txt").read_text() == "1"


PROBE = """
import os
import numba

def report_threads(path, value):
    return {
        "numba": numba.get_num_threads(),
        "numba_pool": numba.config.NUMBA_NUM_THREADS,
        "omp": os.environ["OMP_NUM_THREADS"],
    }

def torch_threads(value, folder):
    import pathlib
    import time
    import torch

    (pathlib.Path(folder) / str(value)).touch()
    deadline = time.monotonic() + 60
    while len(list(pathlib.Path(folder).iterdir())) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)  # returns once the other call has started: they run side by side
    return os.getpid(), torch.get_num_threads(), value
"""


def test_pool_workers_share_the_cores_out(tmp_path, monkeypatch):
    import importlib
    import os
    import sys

    (tmp_path / "threads_probe.py").write_text(PROBE)
    monkeypatch.setattr(sys, "path", [str(tmp_path), *sys.path])  # spawned workers get it too
    probe = importlib.import_module("threads_probe")
    art = Store(tmp_path / "ws").artifact("generate", {"a": 1}, {}, 1)
    units = [Unit(f"u{i}", {"value": i}) for i in range(2)]
    with art.lock():
        report = run_units(probe.report_threads, art, units, workers=2, progress=False)
    share = max(1, (os.cpu_count() or 1) // 2)
    for u in units:
        assert report.results[u.name]["numba"] == share
        # no idle numba threads beyond the share: they slowed two workers beside torch's
        assert report.results[u.name]["numba_pool"] == share
        assert report.results[u.name]["omp"] == str(share)


def test_calls_run_side_by_side_one_per_worker_each_with_its_share(tmp_path, monkeypatch):
    import importlib
    import os
    import sys

    (tmp_path / "threads_probe.py").write_text(PROBE)
    monkeypatch.setattr(sys, "path", [str(tmp_path), *sys.path])
    probe = importlib.import_module("threads_probe")
    (tmp_path / "started").mkdir()
    calls = [(probe.torch_threads, (i, str(tmp_path / "started"))) for i in range(2)]
    results = list(run_calls(calls, workers=2, desc="probe", progress=False))
    pids = {pid for pid, _, _ in results}
    assert sorted(v for _, _, v in results) == [0, 1]
    assert len(pids) == 2 and os.getpid() not in pids  # two worker processes
    assert {t for _, t, _ in results} == {max(1, (os.cpu_count() or 1) // 2)}
    one = list(run_calls(calls, workers=1, desc="probe", progress=False))
    assert [v for *_, v in one] == [0, 1] and {pid for pid, *_ in one} == {os.getpid()}


def test_leftovers_of_a_killed_run_are_cleaned(tmp_path):
    art = Store(tmp_path).artifact("generate", {"a": 1}, {}, 1)
    (art.path / "units" / "u0.partial").mkdir(parents=True)
    (art.path / "manifest.json.partial").write_text("{")
    with art.lock():
        assert not list(art.path.rglob("*.partial"))
    assert not art.done


def test_manifest_written_last_and_version_checked(tmp_path):
    store = Store(tmp_path)
    art = store.artifact("train", {"a": 1}, {}, 1)
    assert store.state(art) == "missing"
    with art.lock():
        assert store.state(art) == "partial"
        art.write_manifest({"units": []}, {"train": {}}, {})
    assert store.state(art) == "done"
    assert art.manifest()["format_version"] == 1
    assert "numpy" in art.manifest()["packages"]
    newer = json.loads(art.manifest_path.read_text())
    newer["format_version"] = 7
    art.manifest_path.write_text(json.dumps(newer))
    with pytest.raises(StoreError, match="format version 7"):
        art.manifest()
    other = store.artifact("train", {"a": 2}, {}, 1)
    assert store.state(other) == "stale"


def test_verify_of_an_empty_workspace_fails_and_version_is_shown(tmp_path):
    from click.testing import CliRunner

    from pipelines.config import CONFIG_DIR
    from reachnav_cli.main import cli

    args = ["--config", str(CONFIG_DIR / "demo.yaml"), "--workspace", str(tmp_path), "verify"]
    empty = CliRunner().invoke(cli, args)
    assert empty.exit_code != 0 and "no finished artifact" in empty.output
    version = CliRunner().invoke(cli, ["--version"])
    assert version.exit_code == 0 and "reachnav, version" in version.output


def test_manifests_record_code_revision_python_and_platform(tmp_path):
    import platform

    art = Store(tmp_path).artifact("train", {"a": 1}, {}, 1)
    with art.lock():
        written = art.write_manifest({}, {}, {})
    prov = written["provenance"]
    assert prov["python"] == platform.python_version() and prov["platform"]
    assert prov["code_revision"]  # the git revision of this checkout
    assert art.manifest()["provenance"] == prov


def test_an_artifact_made_from_since_changed_upstream_content_is_redone(tmp_path):
    from pipelines.stages.common import finished

    store = Store(tmp_path)
    up = store.artifact("compute-values", {"a": 1}, {}, 1)
    with up.lock():
        up.write_manifest({"units": {"ttc-b": {"digest": "d1"}}}, {}, {})
    down = store.artifact("generate", {"b": 1}, {"values": up.key}, 1)
    with down.lock():
        (down.path / "units" / "shard-00000").mkdir(parents=True)
        down.write_manifest({"units": {}}, {}, {"values": up})
    assert finished("generate", down, False, {"values": up}).startswith("generate")
    with up.lock():  # the unit was redone and came out with other bytes
        up.write_manifest({"units": {"ttc-b": {"digest": "d2"}}}, {}, {})
    assert finished("generate", down, False, {"values": up}) is None
    assert not down.done and not (down.path / "units").exists()
