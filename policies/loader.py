"""The policy object for an exported ONNX file, by the file's ``kind`` (``policies.onnx_policy``)."""

from __future__ import annotations

from pathlib import Path

from perception.field import FieldGeometry
from policies.onnx_policy import OnnxNetwork, OnnxPolicy, check_task
from policies.residual import ResidualPolicy


def load_onnx_policy(path: str | Path, field: FieldGeometry, intra_op_threads: int = 1,
                     task: str | None = None) -> OnnxPolicy | ResidualPolicy:
    """An ``OnnxPolicy``, or a ``ResidualPolicy`` for a residual file, whose scripted part plans on
    ``field``, the field the robot plays on (an ``OnnxPolicy`` does not use it). With ``task``, a file
    trained for another task is refused (``policies.onnx_policy.check_task``)."""
    net = OnnxNetwork(path, intra_op_threads)
    if task is not None:
        check_task(net, task)
    if net.kind == "residual":
        return ResidualPolicy(path, field=field, network=net)
    return OnnxPolicy(path, network=net)
