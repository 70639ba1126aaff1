"""`--viz save:` on a live run (realtime-paced rendered flight, the scenes oracle as the frontend, the real
entry point): the recording holds every anchor's point cloud, the tracked camera, quality and lost state,
and the frame-loop time, against what `live_summary.json` counted."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO
from live_helpers import free_udp_port
from oracle_frontend import render_sequence
from test_viz_recording import last, read_rrd

from runtime.viz.scene import FULL_STEP

pytestmark = pytest.mark.slow


def test_live_run_records_the_growing_map(tmp_path: Path) -> None:
    folder = render_sequence("loop2")
    out = tmp_path / "out"
    command = [sys.executable, "-m", "runtime.cli", "--tum", str(folder), "--realtime", "--duration", "8", "-q"]
    command += ["--frontend-factory", "live_factories:loop2_oracle", "--udp-json", f"127.0.0.1:{free_udp_port()}"]
    command += ["-o", str(out), "--viz", f"save:{tmp_path / 'live.rrd'}"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")])}
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, env=env, timeout=240)
    assert result.returncode == 0, result.stderr
    assert "viz: logged" in result.stderr and "Traceback" not in result.stderr
    summary = json.loads((out / "live_summary.json").read_text())
    rows = read_rrd(tmp_path / "live.rrd")
    clouds = {e for e in rows if e.startswith("/world/keyframes/") and e.endswith("/points")}
    dropped = int(result.stderr.split(" dropped)")[0].rsplit("(", 1)[1])
    # on a busy CPU the idle-priority view drops (counted); what it took it records, whatever the load
    assert len(clouds) >= max(1, summary["anchors_received"] - dropped)
    sizes = [len(last(rows, entity, "Points3D:positions")) for entity in clouds]  # confident pixels only
    assert max(sizes) > 1000 and all(size <= (224 // FULL_STEP) ** 2 for size in sizes)
    qualities = [q for batch in rows["/state/quality"] for q in batch.column("Scalars:scalars").to_pylist()]
    assert qualities and all(-1 <= q[0] <= 100 for q in qualities)
    tracked = [t[0] for batch in rows["/state/tracked"] for t in batch.column("Scalars:scalars").to_pylist()]
    assert tracked and set(tracked) <= {0.0, 1.0}
    assert "/timings/frame_loop_ms" in rows
    # a tracked frame the view took shows the camera and the path (how many a loaded machine tracks is not the point)
    assert ("/world/camera" in rows) == ("/world/live_path" in rows) == (1.0 in tracked)
