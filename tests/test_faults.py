"""Faults, with real signals and real processes: Ctrl-C, SIGKILL leftovers, a second run
into a live folder, a full disk."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _child import child_env

from pysph_frac.io.checkpoint import latest_checkpoint, load_checkpoint
from pysph_frac.io.lock import LOCK_NAME

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

SCENE = """
[run]
name = "faults"
steps = {steps}
threads = 1
log_every = 0.2
[output]
dir = "{out}"
vtu_every = {vtu}
checkpoint_every = 0.0
[domain]
lo = [-2e-3, -2e-3, -2e-3]
hi = [2e-3, 2e-3, 2e-3]
[particles]
dx = 2e-4
[[fluid]]
shape = "sphere"
center = [0.0, 0.0, 0.0]
radius = 1.2e-3
[eos]
c = 10.0
"""


def _scene(tmp_path: Path, name: str, steps: int, vtu: float = 0.0) -> tuple[Path, Path]:
    out = tmp_path / name
    p = tmp_path / f"{name}.toml"
    p.write_text(SCENE.format(steps=steps, out=out.as_posix(), vtu=vtu))
    return p, out


def _interactive_signals() -> None:
    """In the child: SIGINT at its default, as in a terminal.  A test run started in
    the background of a shell (nohup, `&`) ignores SIGINT, its children inherit that,
    and a run rightly leaves an ignored signal ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pysph_frac", *args], env=child_env(),
                            cwd=Path(args[1]).parent if len(args) > 1 else None,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_interactive_signals, **kw)


def _wait_for_steps(out: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until the run's log shows progress lines (it is stepping)."""
    t0 = time.time()
    while time.time() - t0 < timeout:
        log = out / "run.log"
        if log.exists() and " step " in log.read_text():
            return
        if proc.poll() is not None:
            raise AssertionError(f"run ended early: {proc.communicate()}")
        time.sleep(0.05)
    raise AssertionError("the run never started stepping")


def test_ctrl_c_checkpoint_resumes_bitwise(tmp_path):
    """Ctrl-C at whatever step the run has reached, then a resume 200 steps further
    (run.steps may change on a resume) equals a run to that step from the start."""
    scene, out = _scene(tmp_path, "a", 10**6)
    proc = _cli("run", str(scene))
    _wait_for_steps(out, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted at step" in err
    ck = latest_checkpoint(out)
    stopped = int(load_checkpoint(ck)["attrs"]["step"])
    assert stopped > 0
    target = stopped + 200
    scene, _ = _scene(tmp_path, "a", target)
    res = _cli("run", str(scene), "--resume")
    _, err = res.communicate(timeout=300)
    assert res.returncode == 0, err
    ref_scene, ref_out = _scene(tmp_path, "b", target)
    ref = _cli("run", str(ref_scene))
    _, err = ref.communicate(timeout=300)
    assert ref.returncode == 0, err
    a = load_checkpoint(latest_checkpoint(out))
    b = load_checkpoint(latest_checkpoint(ref_out))
    assert a["attrs"]["step"] == b["attrs"]["step"] == target
    for k in ("x", "v", "rho"):
        assert np.array_equal(a["arrays"][k], b["arrays"][k]), k


def test_sigterm_stops_at_a_step_boundary_with_a_checkpoint(tmp_path):
    scene, out = _scene(tmp_path, "t", 100000)
    proc = _cli("run", str(scene))
    _wait_for_steps(out, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert latest_checkpoint(out) is not None
    assert not (out / LOCK_NAME).exists()


def test_a_second_run_into_a_live_folder_is_refused(tmp_path):
    scene, out = _scene(tmp_path, "live", 100000)
    first = _cli("run", str(scene))
    try:
        _wait_for_steps(out, first)
        for extra in ([], ["--resume"], ["--overwrite"]):
            second = _cli("run", str(scene), *extra)
            _, err = second.communicate(timeout=120)
            assert second.returncode == 2, err
            assert f"PID {first.pid}" in err and "in use by a live run" in err
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=120)
    assert first.returncode == 130


def test_leftovers_of_a_killed_run_are_cleaned_at_start(tmp_path):
    scene, out = _scene(tmp_path, "k", 100000)
    proc = _cli("run", str(scene))
    _wait_for_steps(out, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert (out / LOCK_NAME).exists()                     # a stale lock: its PID is gone
    stale = out / f".checkpoint_000000010.h5.{proc.pid}.tmp"
    stale.write_bytes(b"partial")
    short, _ = _scene(tmp_path, "k", 20)
    again = _cli("run", str(short), "--overwrite")
    _, err = again.communicate(timeout=120)
    assert again.returncode == 0, err
    assert not stale.exists() and not list(out.glob(".*.tmp"))
    assert not (out / LOCK_NAME).exists()


_FULL_DISK = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)      # a write beyond the limit fails (EFBIG)
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
from pysph_frac.cli import main
sys.exit(main(["run", sys.argv[1]]))
"""


@pytest.mark.skipif(not hasattr(__import__("resource"), "RLIMIT_FSIZE"), reason="no RLIMIT")
def test_a_full_disk_mid_run_exits_1_with_one_line_and_keeps_earlier_files(tmp_path):
    """Files beyond a size limit cannot be written (a disk that fills up): with the limit
    between the size of a VTU frame and that of a checkpoint, the frames are written and
    the first checkpoint is not."""
    scene, out = _scene(tmp_path, "disk", 60, vtu=1e-5)
    text = scene.read_text().replace("checkpoint_every = 0.0", "checkpoint_every = 5e-5")
    scene.write_text(text)
    probe = _cli("run", str(scene))                      # the sizes, without a limit
    probe.communicate(timeout=300)
    assert probe.returncode == 0
    vtu = max(f.stat().st_size for f in out.glob("fluid_*.vtu"))
    ck = min(f.stat().st_size for f in out.glob("checkpoint_*.h5"))
    assert vtu < ck
    for f in out.iterdir():
        f.unlink()
    script = tmp_path / "full.py"
    script.write_text(_FULL_DISK.format(limit=(vtu + ck) // 2))
    r = subprocess.run([sys.executable, str(script), str(scene)], capture_output=True,
                       text=True, timeout=300, env=child_env(), cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if "ERROR" in ln]
    assert len(errors) == 1 and "File too large" in errors[0] and "checkpoint_" in errors[0]
    assert "Traceback" not in r.stderr
    assert not list(out.glob(".*.tmp"))
    frames = sorted(out.glob("fluid_*.vtu"))
    assert len(frames) >= 3
    from pysph_frac.io.vtu import read_vtu
    for f in frames:
        read_vtu(f)                                       # complete, readable
    assert not (out / LOCK_NAME).exists()
