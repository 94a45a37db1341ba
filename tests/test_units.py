"""Pool workers do not outlive a killed stage process."""

import signal
import subprocess
import sys
import textwrap
import time


def _alive(pid: int) -> bool:
    """Running (a zombie that nobody reaped has exited)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_pool_workers_exit_when_the_stage_process_is_killed(tmp_path):
    (tmp_path / "slow.py").write_text(textwrap.dedent("""
        import os, time
        def unit(out, marker):
            with open(marker, "a") as fh:
                fh.write(f"{os.getpid()}\\n")
            time.sleep(120)
    """))
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(tmp_path)!r})
        from slow import unit
        from pipelines.stages.units import Unit, run_units
        from pipelines.store import Store
        art = Store({str(tmp_path / "ws")!r}).artifact("generate", {{}}, {{}}, 1)
        units = [Unit(f"u{{i}}", {{"marker": {str(tmp_path / "pids")!r}}}) for i in range(6)]
        run_units(unit, art, units, workers=2, progress=False)
    """)
    stage = subprocess.Popen([sys.executable, "-c", script])
    pids_file = tmp_path / "pids"
    deadline = time.time() + 60
    while time.time() < deadline and len(pids_file.read_text().split() if pids_file.exists()
                                         else []) < 2:
        time.sleep(0.2)
    workers = [int(p) for p in pids_file.read_text().split()]
    assert len(workers) == 2
    stage.send_signal(signal.SIGKILL)
    stage.wait()
    deadline = time.time() + 15
    while time.time() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.2)
    assert not any(_alive(p) for p in workers)
    assert len(pids_file.read_text().split()) == 2  # no queued unit started after the kill
