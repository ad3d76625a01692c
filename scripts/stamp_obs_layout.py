"""Record the observation layout a shipped ONNX policy was trained on in its metadata (``obs_layout``).

Exports since layout 2 write the entry themselves (``policies.export``); models trained earlier can be stamped
with this script instead of being retrained: the network is left as it is, only the metadata entry is added
(an existing different entry is refused). The layout must agree with the model's input width, as the loader
checks (``policies.onnx_policy.model_layout``). The file is written to a temporary name and then replaced,
so a failure never leaves a half-written model.

    python scripts/stamp_obs_layout.py --layout 1 models/policies/*.onnx models/policies/residual/*.onnx
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def stamp(path: Path, layout: int) -> str:
    import onnx

    from perception.field import get_field
    from policies.loader import load_onnx_policy

    proto = onnx.load(str(path))
    meta = {p.key: p.value for p in proto.metadata_props}
    if "obs_layout" in meta:
        have = json.loads(meta["obs_layout"])
        if have != layout:
            raise SystemExit(f"{path}: already records obs_layout {have}, not {layout}")
        return f"{path}: obs_layout {layout} already recorded"
    entry = proto.metadata_props.add()
    entry.key, entry.value = "obs_layout", json.dumps(layout)
    tmp = path.with_name(".stamp-" + path.name)
    onnx.save(proto, str(tmp))
    try:
        load_onnx_policy(tmp, field=get_field("challenge_2021"))  # the loader's own layout/width checks
    except Exception as exc:  # noqa: BLE001 - any refusal: keep the original file
        tmp.unlink(missing_ok=True)
        raise SystemExit(f"{path}: the stamped model does not load: {exc}") from None
    os.replace(tmp, path)
    return f"{path}: obs_layout {layout} recorded"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layout", type=int, required=True, help="the observation layout the models were trained on")
    ap.add_argument("models", nargs="+", type=Path)
    args = ap.parse_args(argv)
    for path in args.models:
        if not path.is_file():
            raise SystemExit(f"{path}: no such file")
        print(stamp(path, args.layout))
    return 0


if __name__ == "__main__":
    sys.exit(main())
