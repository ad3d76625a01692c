"""The policy object for an exported ONNX file, by the file's ``kind`` (``policies.onnx_policy``)."""

from __future__ import annotations

from pathlib import Path

from perception.field import FieldGeometry
from policies.onnx_policy import OnnxNetwork, OnnxPolicy
from policies.residual import ResidualPolicy


def load_onnx_policy(path: str | Path, field: FieldGeometry, intra_op_threads: int = 1) -> OnnxPolicy | ResidualPolicy:
    """An ``OnnxPolicy``, or a ``ResidualPolicy`` for a residual file, whose scripted part plans on
    ``field``, the field the robot plays on (an ``OnnxPolicy`` does not use it)."""
    net = OnnxNetwork(path, intra_op_threads)
    if net.kind == "residual":
        return ResidualPolicy(path, field=field, network=net)
    return OnnxPolicy(path, network=net)
