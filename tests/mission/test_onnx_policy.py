"""The ONNX policy: built here with the onnx helper API (a train/dev dependency), run with onnxruntime only."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper  # noqa: E402

from fieldste.config import load_env_config  # noqa: E402
from fieldste.features import FEATURE_LAYOUT, feature_size  # noqa: E402
from fieldste.filter import ParticleFilter  # noqa: E402
from fieldste.onnx_policy import LAYOUT_KEY, OnnxPolicy, PolicyModelError  # noqa: E402
from fieldste.policies import POLICIES, make_policy  # noqa: E402
from fieldste.scenarios import generate_scenarios  # noqa: E402

ENV = load_env_config("lab")
F = feature_size(ENV.features.n_components)


def with_layout(model, layout=FEATURE_LAYOUT):
    """Record the feature layout the way `fieldste export` does (None: no metadata)."""
    if layout is not None:
        helper.set_model_props(model, {LAYOUT_KEY: str(layout)})
    return model


def linear_model(path: Path, n_in: int, n_out: int, weight: np.ndarray, bias: np.ndarray,
                 layout=FEATURE_LAYOUT) -> Path:
    """out = obs @ W + b, input 'obs' float32 [N, n_in], output float32 [N, n_out]."""
    w = helper.make_tensor("W", TensorProto.FLOAT, [n_in, n_out], weight.astype(np.float32).ravel().tolist())
    b = helper.make_tensor("b", TensorProto.FLOAT, [n_out], bias.astype(np.float32).ravel().tolist())
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["obs", "W"], ["mm"]), helper.make_node("Add", ["mm", "b"], ["out"])],
        "policy", [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", n_in])],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, ["N", n_out])], initializer=[w, b])
    model = with_layout(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), layout)
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def a_filter() -> ParticleFilter:
    sc = generate_scenarios(ENV, 1, 3)[0]
    pf = ParticleFilter.for_scenario(ENV, sc, np.random.default_rng(0))
    pf.update(2.0, 2.0, 10.0)
    return pf


def test_a_direction_vector_model_loads_and_acts(tmp_path):
    # a constant direction (dx, dy) = (-1, 1): heading atan2(1, -1) = 135 deg whatever the belief
    p = linear_model(tmp_path / "vec.onnx", F, 2, np.zeros((F, 2)), np.array([-1.0, 1.0]))
    pol = OnnxPolicy(p, ENV)
    assert pol.output_kind == "vector" and len(pol.sha256) == 64
    pol.reset()
    h = pol.act(a_filter(), (2.0, 2.0))
    assert h == pytest.approx(math.radians(135.0), abs=1e-6)
    assert pol.last_obs.shape == (1, F) and pol.last_obs.dtype == np.float32


def test_a_heading_model_reads_the_belief_features(tmp_path):
    # heading = 2 * (agent x / W), the position's first feature (before the wind's two): the output depends on
    # the observation
    w = np.zeros((F, 1))
    w[F - 4, 0] = 2.0
    pol = OnnxPolicy(linear_model(tmp_path / "h.onnx", F, 1, w, np.zeros(1)), ENV)
    assert pol.output_kind == "heading"
    pf = a_filter()
    assert pol.act(pf, (2.0, 2.0)) == pytest.approx(2.0 * 2.0 / 8.0, abs=1e-6)
    assert pol.act(pf, (6.0, 2.0)) == pytest.approx(2.0 * 6.0 / 8.0, abs=1e-6)


def test_it_is_registered_as_the_onnx_policy(tmp_path):
    p = linear_model(tmp_path / "vec.onnx", F, 2, np.zeros((F, 2)), np.array([1.0, 0.0]))
    assert "onnx" in POLICIES
    pol = make_policy("onnx", ENV, model_path=str(p))
    assert isinstance(pol, OnnxPolicy) and pol.act(a_filter(), (1.0, 1.0)) == pytest.approx(0.0)
    assert isinstance(make_policy(f"onnx:{p}", ENV), OnnxPolicy)


def test_evaluate_runs_an_onnx_policy_from_the_cli(tmp_path):
    import json

    from mission.cli import main
    p = linear_model(tmp_path / "vec.onnx", F, 2, np.zeros((F, 2)), np.array([1.0, 0.0]))
    out = tmp_path / "e.json"
    assert main(["evaluate", "--env", "lab", "--policy", f"onnx:{p}", "--episodes", "1", "--no-progress",
                 "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["policy"] == f"onnx:{p}" and d["episodes"] == 1


def test_a_missing_model_fails_at_construction_naming_the_file(tmp_path):
    missing = tmp_path / "models" / "nope.onnx"
    with pytest.raises(PolicyModelError, match=rf"not found: {missing}.*\[N, {F}\]"):
        OnnxPolicy(missing, ENV)


def test_a_corrupt_model_fails_at_construction_naming_the_file(tmp_path):
    bad = tmp_path / "corrupt.onnx"
    bad.write_bytes(b"\x08\x07this is not a protobuf model\xff\xfe")
    with pytest.raises(PolicyModelError, match=r"corrupt.onnx: not a loadable ONNX model"):
        OnnxPolicy(bad, ENV)


def test_a_model_for_another_feature_layout_is_refused_naming_both(tmp_path):
    p = linear_model(tmp_path / "old.onnx", F, 2, np.zeros((F, 2)), np.ones(2), layout=1)
    with pytest.raises(PolicyModelError, match=rf"old.onnx: built for feature layout 1, .* layout {FEATURE_LAYOUT}"):
        OnnxPolicy(p, ENV)
    p = linear_model(tmp_path / "bare.onnx", F, 2, np.zeros((F, 2)), np.ones(2), layout=None)
    with pytest.raises(PolicyModelError, match=r"bare.onnx: the model does not say which feature layout"):
        OnnxPolicy(p, ENV)


def test_a_layout_3_model_gets_the_lookahead_features_whatever_the_env_config_says(tmp_path):
    """The model's metadata decides the features: a layout-3 model reads 53 floats (layout 2's 37, then the 16
    look-ahead floats) on an env config without ``features.lookahead``; heading = the information term of heading
    east (float 37 + 8)."""
    from fieldste.features import lookahead_features
    f3 = feature_size(ENV.features.n_components, lookahead=True)
    w = np.zeros((f3, 1))
    w[F + 8, 0] = 1.0
    pol = OnnxPolicy(linear_model(tmp_path / "la.onnx", f3, 1, w, np.zeros(1), layout=3), ENV)
    assert pol.layout == 3 and pol.n_features == 53 and not ENV.features.lookahead
    pf = a_filter()
    h = pol.act(pf, (2.0, 2.0))
    assert pol.last_obs.shape == (1, 53)
    from fieldste.information import subsample
    th, lw = subsample(pf.state.theta, pf.state.logw, ENV.features.n_particles)
    expected = lookahead_features(th, lw, np.array([[2.0, 2.0]]), pf.plume, pol.cfg)[0, 8]
    assert h == pytest.approx(expected, abs=1e-6) and expected > 0
    with pytest.raises(PolicyModelError, match=rf"la37.onnx: input 'obs' has {F} features, expected 53 .*layout 3"):
        OnnxPolicy(linear_model(tmp_path / "la37.onnx", F, 1, np.zeros((F, 1)), np.zeros(1), layout=3), ENV)


def test_a_model_of_the_wrong_input_size_fails_with_expected_and_actual(tmp_path):
    p = linear_model(tmp_path / "small.onnx", 10, 2, np.zeros((10, 2)), np.zeros(2))
    with pytest.raises(PolicyModelError, match=rf"small.onnx: input 'obs' has 10 features, expected {F}"):
        OnnxPolicy(p, ENV)


def test_a_model_with_another_input_name_or_output_shape_is_refused(tmp_path):
    w = helper.make_tensor("W", TensorProto.FLOAT, [F, 3], [0.0] * (F * 3))
    graph = helper.make_graph([helper.make_node("MatMul", ["x", "W"], ["out"])], "g",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", F])],
                              [helper.make_tensor_value_info("out", TensorProto.FLOAT, ["N", 3])], initializer=[w])
    m = with_layout(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]))
    m.ir_version = 8
    onnx.save(m, str(tmp_path / "x.onnx"))
    with pytest.raises(PolicyModelError, match=r"expected an input named 'obs', the model has \['x'\]"):
        OnnxPolicy(tmp_path / "x.onnx", ENV)
    p = linear_model(tmp_path / "three.onnx", F, 3, np.zeros((F, 3)), np.zeros(3))
    with pytest.raises(PolicyModelError, match=r"must be \[N, 1\] .* or \[N, 2\] .*, got \[1, 3\]"):
        OnnxPolicy(p, ENV)


def test_a_mission_with_an_onnx_policy_runs_and_logs_the_model_hash(tmp_path):
    from mission.config import default_mission_config
    from mission.demo import override
    from mission.launch import run_mission
    from mission.log import read_log
    p = linear_model(tmp_path / "east.onnx", F, 2, np.zeros((F, 2)), np.array([1.0, 0.2]))
    cfg = override(default_mission_config(), {"policy": {"onnx": str(p)}, "max_steps": 3})
    result = run_mission(cfg, out_dir=str(tmp_path / "run"))
    log = read_log(result.log_path)
    assert log.header["policy"]["name"] == "onnx" and log.header["policy"]["model_sha256"] == OnnxPolicy(p, ENV).sha256
    assert result.steps == 3
    assert all(d["policy_heading_rad"] == pytest.approx(math.atan2(0.2, 1.0), abs=1e-6) for d in log.of("decision"))


def test_a_mission_with_a_broken_model_fails_before_the_drivers_open(tmp_path):
    from mission.config import default_mission_config
    from mission.demo import override
    from mission.launch import run_mission
    bad = tmp_path / "broken.onnx"
    bad.write_bytes(b"garbage")
    cfg = override(default_mission_config(), {"policy": {"onnx": str(bad)}})
    with pytest.raises(PolicyModelError, match="broken.onnx"):
        run_mission(cfg, out_dir=str(tmp_path / "run"))
    assert not (tmp_path / "run").exists()


def test_the_onnx_policy_never_imports_torch(tmp_path):
    p = linear_model(tmp_path / "vec.onnx", F, 2, np.zeros((F, 2)), np.array([0.0, 1.0]))
    code = ("import sys; from fieldste.config import load_env_config; from fieldste.onnx_policy import OnnxPolicy;"
            f"OnnxPolicy({str(p)!r}, load_env_config('lab'));"
            "import mission.runner, mission.launch, mission.check, mission.demo;"
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_heading_that_would_leave_the_area_is_turned_to_the_closest_one_that_stays(tmp_path):
    from fieldste.onnx_policy import keep_inside
    # lab: 8 m x 8 m, 0.5 m steps; at (7.8, 4) heading east leaves, the closest inside heading is about +-65 deg
    h = keep_inside(0.0, (7.8, 4.0), ENV)
    assert 7.8 + 0.5 * math.cos(h) <= 8.0 and abs(abs(h) - math.acos(0.2 / 0.5)) < math.radians(5.0)
    assert keep_inside(1.0, (4.0, 4.0), ENV) == pytest.approx(1.0)        # inside: unchanged
    # and the policy applies it: a model that always says east, standing at the east wall
    p = linear_model(tmp_path / "east.onnx", F, 2, np.zeros((F, 2)), np.array([1.0, 0.0]))
    pol = OnnxPolicy(p, ENV)
    h = pol.act(a_filter(), (7.9, 2.0))
    assert pol.last_raw_heading == pytest.approx(0.0) and 7.9 + 0.5 * math.cos(h) <= 8.0


def test_the_batched_guard_is_the_same_rule_row_by_row():
    """``keep_inside_batch`` (what training uses) equals ``keep_inside`` (what the robot uses) on every row: the
    + side first, 5 deg steps, inside headings unchanged, rows boxed in keep their heading."""
    from fieldste.episode import keep_inside_batch
    from fieldste.onnx_policy import keep_inside
    rng = np.random.default_rng(0)
    pos = np.concatenate([rng.uniform(0.0, 8.0, (300, 2)), rng.uniform([7.6, 0.0], [8.0, 8.0], (100, 2))])
    h = rng.uniform(-4.0, 4.0, 400)
    batch = keep_inside_batch(h, pos, ENV.step_m, ENV.area_m)
    one = np.array([keep_inside(a, p, ENV) for a, p in zip(h, pos)])
    assert np.allclose(np.angle(np.exp(1j * (batch - one))), 0.0, atol=1e-12)
    new = pos + ENV.step_m * np.stack([np.cos(batch), np.sin(batch)], 1)
    assert np.all((new >= 0.0) & (new <= 8.0))
    moved = np.abs(np.angle(np.exp(1j * (batch - h)))) > 1e-12
    start_out = ~np.all((pos + ENV.step_m * np.stack([np.cos(h), np.sin(h)], 1) >= 0)
                        & (pos + ENV.step_m * np.stack([np.cos(h), np.sin(h)], 1) <= 8.0), axis=1)
    assert np.array_equal(moved, start_out) and start_out.sum() > 30
    # boxed in (an area smaller than a step): the heading is kept
    assert keep_inside_batch([0.3], [(0.1, 0.1)], 1.0, (0.2, 0.2))[0] == pytest.approx(0.3)
    # in a corner, + side blocked up to 180 deg: the first inside heading is on the - side, 55 deg from pi
    assert np.degrees(keep_inside_batch([np.pi], [(0.6, 0.3)], 1.0, (8.0, 8.0))[0]) == pytest.approx(125.0)
    # on a 1 nm wide strip heading at its end: only turning back by 180 deg stays inside
    assert keep_inside_batch([0.0], [(1.5, 0.0)], 1.0, (2.0, 1e-9))[0] == pytest.approx(np.pi)
    # 0.999 m below the north wall heading north: +-5 deg both stay inside, the + side is taken
    assert np.degrees(keep_inside_batch([np.pi / 2], [(4.0, 7.001)], 1.0, (8.0, 8.0))[0]) == pytest.approx(95.0)
    with pytest.raises(ValueError, match="cannot reshape"):                 # one (x, y) per heading
        keep_inside_batch([0.3], [3.0], 1.0, (8.0, 8.0))
    with pytest.raises(ValueError, match=r"heading_rad must be a scalar or shaped \(B,\), got shape \(2, 1\)"):
        keep_inside_batch([[0.3], [0.4]], [(1.0, 1.0), (2.0, 2.0)], 1.0, (8.0, 8.0))
