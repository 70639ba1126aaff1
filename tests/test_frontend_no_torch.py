"""The runtime frontend works on a robot without torch: run it with torch made unimportable."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from conftest import REPO, TINY_MODEL

SCRIPT = textwrap.dedent(
    """
    import importlib.abc, json, sys

    class NoTorch(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch."):
                raise ImportError("torch is not installed on this robot")
            return None

    sys.meta_path.insert(0, NoTorch())
    import numpy as np
    from runtime.onnx.frontend import OnnxFrontend

    frontend = OnnxFrontend(sys.argv[1], providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    view_i = frontend.encode(rng.integers(0, 256, (224, 224, 3), dtype=np.uint8))
    view_j = frontend.encode(rng.integers(0, 256, (224, 224, 3), dtype=np.uint8))
    pair = frontend.associate(view_i, view_j)
    print(json.dumps({
        "torch_loaded": any(m == "torch" or m.startswith("torch.") for m in sys.modules),
        "pose": pair.pose_ij.tolist(),
        "pts3d_shape": list(pair.pts3d_i.shape),
        "finite": bool(np.isfinite(pair.pts3d_j).all() and np.isfinite(pair.conf_i).all()),
    }))
    """
)


def test_onnx_frontend_runs_without_torch() -> None:
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(TINY_MODEL)], capture_output=True, text=True, cwd=REPO, timeout=120
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["torch_loaded"] is False
    assert report["pts3d_shape"] == [224, 224, 3] and report["finite"]
    assert report["pose"][3] == [0.0, 0.0, 0.0, 1.0]
