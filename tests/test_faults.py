"""Faults a careless user, a hostile file or a crashing machine bring (issue 13), one class each.

Paths that escape the workspace; a crafted pickle; damage used silently (a deleted chunk, a
truncated checkpoint or manifest); `--force` during another run; a stage killed under its workers.
Deeper cases live beside the code they test: tests/learning/test_checkpoints.py (every way a
checkpoint or export can be crafted or damaged) and tests/test_pipeline.py (the same faults
through the whole pipeline: damaged value maps, shards and models, kill and resume).
"""

import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import torch
import zarr

from pipelines.stages.common import finished, require, require_intact
from pipelines.stages.units import Unit, run_units
from pipelines.store import Store, StoreError


def _alive(pid: int) -> bool:
    """Running (a zombie that nobody reaped has exited)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


# In the stage process: Ctrl-C taken by a thread other than the main one, once both workers run
# a unit (the kernel hands a process's signal to any of its threads that does not block it)
SIGINT_ON_A_THREAD = """
import os, threading, time
def _interrupt(marker):
    while not os.path.exists(marker) or len(open(marker).read().split()) < 2:
        time.sleep(0.1)
    signal.pthread_kill(threading.get_ident(), signal.SIGINT)
threading.Thread(target=_interrupt, args=(MARKER,), daemon=True).start()
"""


def _start_stage(tmp_path, prelude: str = "") -> tuple[subprocess.Popen, list[int]]:
    """A stage process running 6 slow units on 2 workers, once both workers have started one
    (prelude: code the stage runs first, MARKER the file the units write their pids to)."""
    (tmp_path / "slow.py").write_text(
        textwrap.dedent("""
        import os, time
        def unit(out, marker):
            with open(marker, "a") as fh:
                fh.write(f"{os.getpid()}\\n")
            time.sleep(120)
    """)
    )
    script = textwrap.dedent(f"""
        import signal, sys
        sys.path.insert(0, {str(tmp_path)!r})
        from slow import unit
        from pipelines.stages.units import Unit, run_units
        from pipelines.store import Store
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # as the CLI does
        # Ctrl-C's default, as in a terminal's foreground job: a shell starts background jobs,
        # and what they start (pytest run by `cmd &`), with SIGINT ignored
        signal.signal(signal.SIGINT, signal.default_int_handler)
        import faulthandler
        faulthandler.register(signal.SIGUSR1, all_threads=True)  # _wait_for's report
        MARKER = {str(tmp_path / "pids")!r}
        {{prelude}}
        art = Store({str(tmp_path / "ws")!r}).artifact("generate", {{}}, {{}}, 1)
        units = [Unit(f"u{{i}}", {{"marker": MARKER}}) for i in range(6)]
        run_units(unit, art, units, workers=2, progress=False)
    """).replace("{prelude}", prelude)
    stage = subprocess.Popen([sys.executable, "-c", script], start_new_session=True)
    pids_file = tmp_path / "pids"
    deadline = time.time() + 60
    while time.time() < deadline and len(_pids(pids_file)) < 2:
        time.sleep(0.2)
    workers = _pids(pids_file)
    assert len(workers) == 2
    return stage, workers


def _wait_for(stage: subprocess.Popen, seconds: float) -> None:
    """Wait for the stage to end; if it does not, have it print every thread's stack (to the
    test's captured stderr) and end it, then fail."""
    try:
        stage.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        stage.send_signal(signal.SIGUSR1)
        time.sleep(2.0)
        os.killpg(stage.pid, signal.SIGKILL)
        raise


def _pids(path) -> list[int]:
    return [int(p) for p in path.read_text().split()] if path.exists() else []


@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM", "Ctrl-C", "Ctrl-C on a thread"])
def test_a_stopped_stage_ends_its_workers_and_starts_no_queued_unit(tmp_path, how):
    stage, workers = _start_stage(
        tmp_path, SIGINT_ON_A_THREAD if how == "Ctrl-C on a thread" else ""
    )
    if how == "Ctrl-C":  # the terminal sends SIGINT to the whole foreground process group
        os.killpg(stage.pid, signal.SIGINT)
    elif how != "Ctrl-C on a thread":  # that one the stage sends itself
        stage.send_signal(getattr(signal, how))
    _wait_for(stage, 15)  # at once, not after the running units' 120 s
    deadline = time.time() + 15
    while time.time() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.2)
    assert not any(_alive(p) for p in workers)
    time.sleep(1.0)
    assert len(_pids(tmp_path / "pids")) == 2  # no queued unit started after the stop
    committed = (tmp_path / "ws" / "generate").glob("*/units/u[0-9]")
    assert not list(committed)
    partials = list((tmp_path / "ws" / "generate").glob("*/units/*.partial"))
    if how != "SIGKILL":  # issue 32: a stage that could clean up did, before it exited
        assert not partials
        return
    assert len(partials) == 2  # a SIGKILLed stage's leftovers: the next run removes them
    with Store(tmp_path / "ws").artifact("generate", {}, {}, 1).lock():
        assert not list((tmp_path / "ws" / "generate").glob("*/units/*.partial"))


# --force during another run, and paths out of the workspace


def _hold_lock(root, ready, release):
    art = Store(root).artifact("train", {"a": 1}, {}, 1)
    with art.lock():
        ready.set()
        release.wait(10)


def test_a_second_process_fails_clearly_on_a_locked_artifact(tmp_path):
    ctx = multiprocessing.get_context("fork")  # the holder needs no fresh interpreter
    ready, release = ctx.Event(), ctx.Event()
    proc = ctx.Process(target=_hold_lock, args=(tmp_path, ready, release))
    proc.start()
    try:
        assert ready.wait(30)
        art = Store(tmp_path).artifact("train", {"a": 1}, {}, 1)
        with pytest.raises(StoreError, match="another reachnav process"):
            with art.lock(wait_s=0.3):
                pass
    finally:
        release.set()
        proc.join(10)
    with art.lock():
        pass


def test_force_waits_for_no_one_and_deletes_nothing_another_process_holds(tmp_path):
    ctx = multiprocessing.get_context("fork")
    ready, release = ctx.Event(), ctx.Event()
    art = Store(tmp_path).artifact("train", {"a": 1}, {}, 1)
    (art.path / "units" / "u0").mkdir(parents=True)
    proc = ctx.Process(target=_hold_lock, args=(tmp_path, ready, release))
    proc.start()
    try:
        assert ready.wait(30)
        with pytest.raises(StoreError, match="another reachnav process"):
            finished("train", art, force=True)
        assert (art.path / "units" / "u0").is_dir()
    finally:
        release.set()
        proc.join(10)
    assert finished("train", art, force=True) is None and not (art.path / "units").exists()


@pytest.mark.parametrize(
    "name", ["../../../../x", "a/b", "..", ".", "", ".hidden", "a/../b", "x..y", "/abs", "a\\b"]
)
def test_unit_names_with_separators_or_dotdot_are_refused(tmp_path, name):
    art = Store(tmp_path / "ws").artifact("generate", {"a": 1}, {}, 1)
    with pytest.raises(StoreError, match="unit name"):
        art.unit_path(name)
    with pytest.raises(StoreError, match="unit name"):
        with art.unit(name):
            pass
    assert not (tmp_path / "x").exists() and not (tmp_path / "ws").exists()


def test_store_unit_names_from_names_are_checked():
    from pipelines.store import ttc_unit, ttr_unit

    assert ttc_unit("procedural-1") == "ttc-procedural-1"
    assert ttr_unit({"task_id": "b-0001", "goal_id": ""}) == "ttr-b-0001"
    with pytest.raises(StoreError):
        ttc_unit("../../../../x")
    with pytest.raises(StoreError):
        ttr_unit({"task_id": "ok", "goal_id": "../g"})
    with pytest.raises(StoreError):
        ttr_unit({"task_id": "a/../../b"})


def test_a_unit_folder_that_is_a_symlink_out_of_the_workspace_is_refused(tmp_path):
    art = Store(tmp_path / "ws").artifact("generate", {"a": 1}, {}, 1)
    (art.path / "units").mkdir(parents=True)
    (tmp_path / "outside").mkdir()
    (art.path / "units" / "u0").symlink_to(tmp_path / "outside")
    with pytest.raises(StoreError, match="outside"):
        art.unit_path("u0")
    assert art.unit_path("u1") == art.path / "units" / "u1"


@pytest.mark.parametrize("damage", ["half", "empty", "list", "binary"])
def test_a_damaged_manifest_is_not_done(tmp_path, damage):
    store = Store(tmp_path)
    art = store.artifact("train", {"a": 1}, {}, 1)
    with art.lock():
        art.write_manifest({"units": {}}, {"train": {}}, {})
    text = art.manifest_path.read_bytes()
    art.manifest_path.write_bytes(
        {"half": text[: len(text) // 2], "empty": b"", "list": b"[1]", "binary": b"\xff\xfe\x00"}[
            damage
        ]
    )
    assert not art.done and store.state(art) == "damaged"
    assert str(art.manifest_path) in art.damage
    with pytest.raises(StoreError) as err:
        art.manifest()
    assert str(art.manifest_path) in str(err.value) and "damaged" in str(err.value)
    with pytest.raises(StoreError) as err:  # a downstream stage names the file too
        require(art, "the model", "reachnav train")
    assert str(art.manifest_path) in str(err.value) and "reachnav train" in str(err.value)
    with art.lock():  # a rerun of the stage writes it anew
        art.write_manifest({"units": {}}, {"train": {}}, {})
    assert art.done and store.state(art) == "done" and art.damage is None


def test_status_shows_a_damaged_manifest(tmp_path):
    from click.testing import CliRunner

    from pipelines.config import CONFIG_DIR
    from reachnav_cli.main import cli

    args = ["--config", str(CONFIG_DIR / "demo.yaml"), "--workspace", str(tmp_path), "status"]
    first = CliRunner().invoke(cli, args)
    assert first.exit_code == 0, first.output
    stage, _, key = first.output.splitlines()[0].split()[:3]
    manifest = tmp_path / stage / key / "manifest.json"
    manifest.parent.mkdir(parents=True)
    manifest.write_text('{"stage": "compute-values", "key": "')  # cut off mid-write
    shown = CliRunner().invoke(cli, args)
    assert shown.exit_code == 0 and shown.output.splitlines()[0].split()[-1] == "damaged"


def _finished_workspace(tmp_path) -> tuple[list[str], list]:
    """The tiny config's CLI arguments and its artifacts, each finished with a sound manifest."""
    from pipelines.config import load_config
    from pipelines.stages.common import fingerprints
    from pipelines.stages.plan import make_plan

    args = ["--config", "tests/data/tiny.yaml", "--workspace", str(tmp_path)]
    cfg = load_config("tests/data/tiny.yaml")
    arts = [a for _, _, a in make_plan(cfg, Store(tmp_path), fingerprints(cfg)).rows()]
    for art in arts:
        with art.lock():
            art.write_manifest({"units": {}}, {}, {})
    return args, arts


@pytest.mark.parametrize("damage", ["truncated", "incomplete", "another config's, truncated"])
def test_verify_fails_naming_each_damaged_manifest(tmp_path, damage):
    from click.testing import CliRunner

    from reachnav_cli.main import cli

    args, arts = _finished_workspace(tmp_path)
    assert CliRunner().invoke(cli, args + ["verify"]).exit_code == 0
    if damage == "another config's, truncated":
        other = Store(tmp_path).artifact("generate", {"other": 1}, {}, arts[1].version)
        with other.lock():
            other.write_manifest({"units": {}}, {}, {})
        target = other.manifest_path
    else:
        target = arts[0].manifest_path
    text = target.read_text()
    target.write_text(text[: len(text) // 2] if "truncated" in damage else '{"units": {}}')
    result = CliRunner().invoke(cli, args + ["verify"])
    assert result.exit_code == 2, result.output
    error = result.output.splitlines()[-1]
    assert error.startswith("reachnav: error: 1 damaged manifests") and str(target) in error
    assert sum(" ok" in line for line in result.output.splitlines()) == len(arts) - (
        damage != "another config's, truncated"
    )


def _file_unit(out, text):
    (out / "f.txt").write_text(text)
    return {}


def test_a_stage_that_redoes_a_damaged_manifest_says_so_and_rechecks_its_units(tmp_path):
    art = Store(tmp_path).artifact("compute-values", {"a": 1}, {}, 1)
    units = [Unit(f"u{i}", {"text": f"unit {i}"}) for i in range(2)]
    with art.lock():
        report = run_units(_file_unit, art, units, progress=False)
        art.write_manifest({"units": report.results}, {}, {})
    assert "redone" not in report.line("compute-values", art.key)
    art.manifest_path.write_text(art.manifest_path.read_text()[:40])
    (art.unit_path("u1") / "f.txt").write_text("tampered")  # unseen without the manifest's digest
    with art.lock():
        report = run_units(_file_unit, art, units, progress=False)
    line = report.line("compute-values", art.key)
    assert "1 units done, 1 skipped" in line
    assert "redone after a damaged manifest, not valid JSON" in line
    assert (art.unit_path("u1") / "f.txt").read_text() == "unit 1"


# damage is refused, never used: a deleted chunk, a crafted or truncated file


def _zarr_unit(out, value):
    array = zarr.open_array(out / "v.zarr", mode="w", shape=(4, 4), chunks=(2, 2), dtype="f4")
    array[:] = value
    return {}


def test_a_deleted_chunk_is_refused_by_the_stage_that_reads_it(tmp_path):
    art = Store(tmp_path).artifact("compute-values", {"a": 1}, {}, 1)
    with art.lock():
        report = run_units(_zarr_unit, art, [Unit("ttc-b", {"value": 7.0})], progress=False)
        art.write_manifest({"units": {"ttc-b": report.results["ttc-b"]}}, {}, {})
    require_intact(art, "the value maps", "reachnav compute-values")
    chunks = sorted(p for p in (art.unit_path("ttc-b") / "v.zarr" / "c").rglob("*") if p.is_file())
    chunks[0].unlink()
    values = zarr.open_array(art.unit_path("ttc-b") / "v.zarr", mode="r")[:]
    assert (values == 0).sum() == 4  # what a reader that trusts it would get: silent zeros
    with pytest.raises(StoreError) as err:
        require_intact(art, "the value maps", "reachnav compute-values")
    assert "ttc-b" in str(err.value) and "run `reachnav compute-values`" in str(err.value)


class _Evil:
    """Unpickling this runs `touch MARKER`, as a crafted model.pt would."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_a_crafted_model_file_runs_nothing_when_evaluate_loads_it(tmp_path):
    from pipelines.stages.common import load_model

    marker, path = tmp_path / "MARKER", tmp_path / "model.pt"
    path.write_bytes(pickle.dumps({"format": "reachnav.navnet", "x": _Evil(marker)}, protocol=2))
    with pytest.raises(StoreError, match="not a reachnav model export") as err:
        load_model(str(path), "wayptnav")
    assert str(path) in str(err.value) and not marker.exists()


def test_training_resumes_from_the_newest_sound_checkpoint(tmp_path):
    from pipelines.learning.checkpoints import CheckpointWarning, last_checkpoint, save_checkpoint

    save_checkpoint(tmp_path, 2, {"w": torch.zeros(2)})
    newest = save_checkpoint(tmp_path, 4, {"w": torch.ones(2)})
    newest.write_bytes(newest.read_bytes()[:100])  # cut off mid-write
    with pytest.warns(CheckpointWarning) as caught:
        assert last_checkpoint(tmp_path).name == "step-000002.pt"
    text = " ".join(str(w.message) for w in caught)
    assert "step-000004.pt" in text and "damaged" in text and "older checkpoint" in text
