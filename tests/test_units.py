"""Pool workers do not outlive a stopped stage process, nor start its queued units."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest


def _alive(pid: int) -> bool:
    """Running (a zombie that nobody reaped has exited)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _start_stage(tmp_path) -> tuple[subprocess.Popen, list[int]]:
    """A stage process running 6 slow units on 2 workers, once both workers have started one."""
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
        art = Store({str(tmp_path / "ws")!r}).artifact("generate", {{}}, {{}}, 1)
        units = [Unit(f"u{{i}}", {{"marker": {str(tmp_path / "pids")!r}}}) for i in range(6)]
        run_units(unit, art, units, workers=2, progress=False)
    """)
    stage = subprocess.Popen([sys.executable, "-c", script], start_new_session=True)
    pids_file = tmp_path / "pids"
    deadline = time.time() + 60
    while time.time() < deadline and len(_pids(pids_file)) < 2:
        time.sleep(0.2)
    workers = _pids(pids_file)
    assert len(workers) == 2
    return stage, workers


def _pids(path) -> list[int]:
    return [int(p) for p in path.read_text().split()] if path.exists() else []


@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM", "Ctrl-C"])
def test_a_stopped_stage_ends_its_workers_and_starts_no_queued_unit(tmp_path, how):
    stage, workers = _start_stage(tmp_path)
    if how == "Ctrl-C":  # the terminal sends SIGINT to the whole foreground process group
        os.killpg(stage.pid, signal.SIGINT)
    else:
        stage.send_signal(getattr(signal, how))
    stage.wait(timeout=15)  # at once, not after the running units' 120 s
    deadline = time.time() + 15
    while time.time() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.2)
    assert not any(_alive(p) for p in workers)
    time.sleep(1.0)
    assert len(_pids(tmp_path / "pids")) == 2  # no queued unit started after the stop
    committed = (tmp_path / "ws" / "generate").glob("*/units/u[0-9]")
    assert not list(committed)
