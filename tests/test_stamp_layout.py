"""scripts/stamp_obs_layout.py, and every shipped ONNX policy recording its observation layout."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "models" / "policies").rglob("*.onnx"))


def _meta(path: Path) -> dict:
    return {p.key: json.loads(p.value) for p in onnx.load(str(path)).metadata_props}


def _stamp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "stamp_obs_layout.py"), *args],
                          capture_output=True, text=True, cwd=ROOT)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_shipped_policy_records_its_layout(path):
    from perception.field import get_field
    from policies.loader import load_onnx_policy

    # The from-scratch models were trained on layout 3 (the pose belief); the older ones on layout 1.
    layout = 3 if "scratch" in path.relative_to(ROOT).parts else 1
    meta = _meta(path)
    assert meta.get("obs_layout") == layout
    assert load_onnx_policy(path, field=get_field(meta.get("field", "challenge_2021"))).obs_layout == layout


def test_stamp_refuses_a_layout_the_width_contradicts_and_keeps_the_file(tmp_path):
    src = tmp_path / "grab_ball.onnx"
    shutil.copy(SHIPPED[0], src)
    proto = onnx.load(str(src))
    del proto.metadata_props[:]
    onnx.save(proto, str(src))
    before = src.read_bytes()
    r = _stamp("--layout", "3", str(src))
    assert r.returncode != 0 and "does not load" in r.stderr and "layout 3" in r.stderr
    assert src.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["grab_ball.onnx"]
    r = _stamp("--layout", "1", str(src))
    assert r.returncode == 0, r.stderr
    assert _meta(src)["obs_layout"] == 1
    r = _stamp("--layout", "2", str(src))
    assert r.returncode != 0 and "already records obs_layout 1" in r.stderr
