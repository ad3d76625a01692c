"""Observation layout versions: models trained on layout 1 (35 floats, the shipped ones) or 2 (38 floats) get
the prefix of the current vector (layout 3, 45 floats); any other mismatch is refused with one line naming
both layouts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception import observation as layout

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")
from onnx import TensorProto, helper  # noqa: E402

from perception.field import CHALLENGE_2021  # noqa: E402
from policies.loader import load_onnx_policy  # noqa: E402
from policies.onnx_policy import OnnxPolicy, PolicyFileError  # noqa: E402
from policies.residual import (ResidualPolicy, residual_action, residual_feature_size,  # noqa: E402
                               residual_features)

MODELS = Path(__file__).resolve().parents[1] / "models" / "policies"


def linear_model(path, n_in: int, meta: dict | None = None, dynamic: bool = False):
    w = np.random.default_rng(n_in).normal(0.0, 0.1, (n_in, 5)).astype(np.float32)
    x = helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", "n" if dynamic else n_in])
    y = helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 5])
    node = helper.make_node("MatMul", ["obs", "w"], ["action"])
    graph = helper.make_graph([node], "g", [x], [y], [helper.make_tensor("w", TensorProto.FLOAT, w.shape, w.ravel().tolist())])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    if meta:
        helper.set_model_props(model, {k: str(v) for k, v in meta.items()})
    onnx.save(model, str(path))
    return w


def observation(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1.0, 1.0, layout.OBS_SIZE).astype(np.float32)
    obs[layout.index("task", "target_given")] = 1.0
    return obs


@pytest.mark.parametrize("meta, dynamic", [({}, False), ({"obs_layout": 1}, False), ({"obs_layout": 1}, True),
                                           ({"obs_size": 35}, True)])
def test_a_layout_1_policy_sees_the_first_35_floats(tmp_path, meta, dynamic):
    w = linear_model(tmp_path / "old.onnx", 35, meta, dynamic)
    policy = OnnxPolicy(tmp_path / "old.onnx")
    assert policy.obs_layout == 1
    obs = observation(0)
    np.testing.assert_allclose(policy(obs), np.clip(obs[:35] @ w, -1, 1), atol=1e-6)
    batch = np.stack([observation(1), observation(2)])
    np.testing.assert_allclose(policy.act_batch(batch), np.clip(batch[:, :35] @ w, -1, 1), atol=1e-6)
    w2 = linear_model(tmp_path / "two.onnx", 38, {"obs_layout": 2})
    two = OnnxPolicy(tmp_path / "two.onnx")
    assert two.obs_layout == 2
    np.testing.assert_allclose(two(obs), np.clip(obs[:38] @ w2, -1, 1), atol=1e-6)
    assert OnnxPolicy(tmp_path / "old.onnx").obs_layout == 1
    linear_model(tmp_path / "two_plain.onnx", 38)  # no metadata: the version of its width
    assert OnnxPolicy(tmp_path / "two_plain.onnx").obs_layout == 2
    w3 = linear_model(tmp_path / "new.onnx", 45, {"obs_layout": 3})
    np.testing.assert_allclose(OnnxPolicy(tmp_path / "new.onnx")(obs), np.clip(obs @ w3, -1, 1), atol=1e-6)


@pytest.mark.parametrize("n_in, meta, match", [
    (35, {"obs_layout": 3}, r"layout 3 \(45 floats\) but takes 35 floats; this version's layout is 3 \(45 floats\)"),
    (45, {"obs_layout": 2}, r"layout 2 \(38 floats\) but takes 45 floats; this version's layout is 3 \(45 floats\)"),
    (45, {"obs_layout": 7}, r"layout 7, which this version does not know; this version's layout is 3"),
    (36, {}, r"36-float observations, which is no observation layout .*1: 35, 2: 38, 3: 45"),
    (45, {"obs_size": 35}, r"obs_size 35 but takes 45"),
])
def test_other_mismatches_are_refused_in_one_line(tmp_path, n_in, meta, match):
    linear_model(tmp_path / "m.onnx", n_in, meta)
    with pytest.raises(PolicyFileError, match=match) as err:
        OnnxPolicy(tmp_path / "m.onnx")
    assert "\n" not in str(err.value) and str(tmp_path / "m.onnx") in str(err.value)


@pytest.mark.parametrize("path", sorted(MODELS.glob("*.onnx")) + sorted((MODELS / "residual").glob("*.onnx")),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_shipped_models_are_layout_1_and_get_the_prefix(path):
    policy = load_onnx_policy(path, CHALLENGE_2021)
    assert policy.obs_layout == 1
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    obs = observation(3)
    if isinstance(policy, ResidualPolicy):
        assert session.get_inputs()[0].shape[1] == residual_feature_size(policy.gated, 1)
        action = policy(obs)
        twin = load_onnx_policy(path, CHALLENGE_2021)  # the same steps by hand, on the layout-1 features
        base = twin.scripted(obs)
        features = residual_features(obs, base, twin.scripted.snapshot, twin.field, twin.gated, layout=1)
        current = residual_features(obs, base, twin.scripted.snapshot, twin.field, twin.gated)
        # Layout 1's features are the current ones without the task and pose floats after the observation.
        np.testing.assert_array_equal(features, np.delete(current, range(35, 45)))
        delta = np.clip(session.run(None, {session.get_inputs()[0].name: features[None]})[0][0], -1, 1)
        assert delta.shape == ((4,) if twin.gated else (3,))
        np.testing.assert_allclose(action, residual_action(twin.scripted, base, delta, twin.scale), atol=1e-6)
    else:
        (expected,) = session.run(None, {session.get_inputs()[0].name: obs[None, :35]})[0]
        np.testing.assert_allclose(policy(obs), np.clip(expected, -1, 1), atol=1e-6)
