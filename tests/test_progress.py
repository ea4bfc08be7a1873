"""Progress of long commands: a line on stderr at least every interval when not on a terminal."""

from __future__ import annotations

import io
import subprocess
import sys
import time
from pathlib import Path

import trimesh

from qdgset.progress import Progress, format_duration


def test_lines_keep_coming_while_the_caller_is_busy():
    buf = io.StringIO()
    with Progress("qdgset thing", total=4, unit="objects", stream=buf, tty=False, interval=0.2) as p:
        p.update(completed=1, trials=1234, robust=5)
        time.sleep(1.0)  # one long call, no update: the display thread still writes
    lines = buf.getvalue().splitlines()
    assert len(lines) >= 4
    assert lines[0].startswith("qdgset thing: 1/4 objects · trials 1,234 · robust 5 · elapsed ")
    assert all("ETA" in ln for ln in lines) and lines[-1].endswith("· done")


def test_poll_gives_live_values_and_eta():
    buf = io.StringIO()
    spent = {"n": 0}
    with Progress("qdgset search box", total=100, unit="trials", stream=buf, tty=False, interval=0.1,
                  poll=lambda: {"completed": spent["n"]}) as _p:
        for _ in range(5):
            spent["n"] += 10
            time.sleep(0.1)
    last = buf.getvalue().splitlines()[-1]
    assert "50/100 trials" in last and "ETA" in last and "ETA ?" not in last


def test_quiet_writes_nothing_and_bar_on_a_terminal():
    buf = io.StringIO()
    with Progress("x", total=3, stream=buf, quiet=True, interval=0.05) as p:
        p.update(completed=2)
        p.log("hello")
        time.sleep(0.2)
    assert buf.getvalue() == ""
    buf = io.StringIO()
    with Progress("qdgset bar", total=3, stream=buf, tty=True) as p:
        p.update(completed=3, robust=7)
    assert "qdgset bar" in buf.getvalue() and "robust 7" in buf.getvalue()


def test_durations():
    assert [format_duration(x) for x in (None, 5, 65, 3700)] == ["?", "5s", "1m05s", "1h01m"]


def _cli(args, tmp_path, **env):
    import os

    e = dict(os.environ, QDGSET_PROGRESS_INTERVAL="0.5", **env)
    exe = Path(sys.executable).parent / "qdgset"
    cmd = ([str(exe)] if exe.exists() else [sys.executable, "-m", "qdgset"]) + args
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=e, cwd=tmp_path)


def test_search_prints_progress_lines_in_a_log(tmp_path):
    trimesh.creation.box(extents=(0.04, 0.05, 0.06)).export(tmp_path / "box.obj")
    r = _cli(["search", "box.obj", "--mass", "0.1", "--budget", "300", "--batch", "100", "--protocol", "qdg-shake-fast",
              "--out", "g.h5"], tmp_path)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("qdgset search")]
    assert lines, r.stderr
    assert "/300 trials" in lines[-1] and "robust" in lines[-1] and "ETA" in lines[-1]
    assert "\x1b[" not in r.stderr  # no terminal escape codes in a log
