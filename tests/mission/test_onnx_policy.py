"""The ONNX policy: built here with the onnx helper API (a train/dev dependency), run with onnxruntime only."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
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


# ------------------------------------------------------------------------------------------------ the model's env


def env_model(path: Path, meta: dict, layout=FEATURE_LAYOUT) -> Path:
    """A constant-direction model of ``layout`` whose ONNX metadata also holds ``meta`` (the env keys)."""
    from fieldste.features import LOOKAHEAD_LAYOUT
    n = feature_size(ENV.features.n_components, layout == LOOKAHEAD_LAYOUT)
    p = linear_model(path, n, 2, np.zeros((n, 2)), np.array([1.0, 0.0]), layout=layout)
    model = onnx.load(str(p))
    helper.set_model_props(model, {LAYOUT_KEY: str(layout), **meta})
    onnx.save(model, str(p))
    return p


def test_a_model_for_another_env_is_refused_naming_both_and_the_input_size_that_env_needs(tmp_path):
    p = env_model(tmp_path / "env2.onnx", {"fieldste.env": "env2"}, layout=3)
    with pytest.raises(PolicyModelError) as err:
        OnnxPolicy(p, ENV)
    text = str(err.value)
    assert "env2.onnx: trained for env env2 (60 m x 60 m, 2 m steps), asked to run in env lab (8 m x 8 m, " \
           "0.5 m steps): the env name, area and step length differ" in text
    assert "env lab gives a layout-3 model 'obs' float32 [N, 53] (K = 3)" in text and "--allow-other-env" in text
    pol = OnnxPolicy(p, ENV, allow_other_env=True)            # on purpose: it runs, and says why
    assert pol.model_env == "env2" and pol.other_env.startswith("trained for env env2")
    assert pol.act(a_filter(), (4.0, 4.0)) == pytest.approx(0.0)


def test_only_the_env_name_may_differ_or_only_the_geometry(tmp_path):
    env1 = load_env_config("env1")
    p = env_model(tmp_path / "e2.onnx", {"fieldste.env": "env2"})
    with pytest.raises(PolicyModelError, match=r"asked to run in env env1 \(60 m x 60 m, 2 m steps\): the env name "
                                               r"differs;"):
        OnnxPolicy(p, env1)
    import dataclasses
    for change, what in (({"area_m": (10.0, 8.0)}, "area differs"), ({"step_m": 0.25}, "step length differs"),
                         ({"area_m": (8.0, 10.0)}, "area differs")):
        other = dataclasses.replace(ENV, **change)                # the same name, another geometry
        with pytest.raises(PolicyModelError, match=f"the {what};"):
            OnnxPolicy(env_model(tmp_path / "lab.onnx", {"fieldste.env": "lab"}), other)
    OnnxPolicy(env_model(tmp_path / "lab.onnx", {"fieldste.env": "lab"}), ENV)       # the lab model in the lab


def test_a_recorded_area_and_step_are_what_the_env_must_fit(tmp_path):
    import dataclasses
    big = dataclasses.replace(ENV, name="hall", area_m=(20.0, 12.0), step_m=1.0)
    meta = {"fieldste.env": "hall", "fieldste.area_m": "20.0,12.0", "fieldste.step_m": "1.0"}
    OnnxPolicy(env_model(tmp_path / "hall.onnx", meta), big)      # not an embedded env: the metadata decides
    with pytest.raises(PolicyModelError, match=r"trained for env hall \(20 m x 12 m, 1 m steps\), asked to run in "
                                               r"env hall \(20 m x 12 m, 0.5 m steps\): the step length differs"):
        OnnxPolicy(env_model(tmp_path / "hall.onnx", meta), dataclasses.replace(big, step_m=0.5))
    with pytest.raises(PolicyModelError, match="the area differs"):
        OnnxPolicy(env_model(tmp_path / "hall.onnx", meta), dataclasses.replace(big, area_m=(20.0, 12.5)))
    # a recorded geometry overrides the embedded env's of the same name
    lab10 = dataclasses.replace(ENV, area_m=(10.0, 10.0))
    OnnxPolicy(env_model(tmp_path / "lab10.onnx", {"fieldste.env": "lab", "fieldste.area_m": "10,10",
                                                   "fieldste.step_m": "0.5"}), lab10)
    with pytest.raises(PolicyModelError, match="unreadable env geometry"):
        OnnxPolicy(env_model(tmp_path / "bad.onnx", {"fieldste.env": "lab", "fieldste.area_m": "8"}), ENV)


def test_a_model_that_does_not_say_its_env_loads_with_a_warning(tmp_path):
    from fieldste.onnx_policy import ModelEnvWarning
    p = linear_model(tmp_path / "old.onnx", F, 2, np.zeros((F, 2)), np.array([1.0, 0.0]))
    with pytest.warns(ModelEnvWarning, match=r"old.onnx: the model does not say which env .*running it in env lab "
                                             r"unchecked") as rec:
        pol = OnnxPolicy(p, ENV)
    assert len(rec) == 1 and pol.model_env is None and pol.other_env is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        OnnxPolicy(env_model(tmp_path / "lab.onnx", {"fieldste.env": "lab"}), ENV)   # a fitting model: no word


def test_the_not_found_message_quotes_the_input_sizes_the_env_reads(tmp_path):
    with pytest.raises(PolicyModelError, match=r"not found: .*none.onnx \(expected a .onnx file for env lab taking "
                                               r"'obs' float32 \[N, 53\] \(feature layout 3, with look-ahead, the "
                                               r"shipped models'\) or \[N, 37\] \(layout 2\), for K = 3\)"):
        OnnxPolicy(tmp_path / "none.onnx", ENV)


def test_evaluate_refuses_a_model_of_another_env_and_records_an_allowed_one(tmp_path, capsys):
    from mission.cli import main
    p = env_model(tmp_path / "e1.onnx", {"fieldste.env": "env1"})
    args = ["evaluate", "--env", "lab", "--policy", f"onnx:{p}", "--episodes", "1", "--no-progress"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "fieldste evaluate: error:" in err and "trained for env env1" in err and "env lab" in err
    out = tmp_path / "e.json"
    assert main(args + ["--allow-other-env", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    (line,) = [ln for ln in err.splitlines() if "warning" in ln]        # one line, not Python's two
    assert line.startswith("fieldste evaluate: warning: ") and "run anyway (allow_other_env)" in line
    d = __import__("json").loads(out.read_text())
    assert d["allow_other_env"] is True and d["model_env"] == "env1" and "asked to run in env lab" in d["other_env"]
    assert main(["evaluate", "--env", "env1", "--policy", f"onnx:{p}", "--episodes", "1", "--no-progress",
                 "--json", str(out)]) == 0
    capsys.readouterr()
    assert "allow_other_env" not in __import__("json").loads(out.read_text())   # its own env: nothing to record


def test_evaluate_of_an_old_model_warns_once_in_one_line_whatever_the_workers(tmp_path, capsys):
    from mission.cli import main
    p = linear_model(tmp_path / "old.onnx", F, 2, np.zeros((F, 2)), np.array([1.0, 0.0]))
    assert main(["evaluate", "--env", "lab", "--policy", f"onnx:{p}", "--episodes", "6", "--workers", "2",
                 "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert [ln for ln in err.splitlines() if ln.strip()] == [
        f"fieldste evaluate: warning: {p}: the model does not say which env it was trained for (no 'fieldste.env' "
        f"metadata, an older export); running it in env lab unchecked"]


def test_demo_refuses_a_model_of_another_env_and_logs_an_allowed_one(tmp_path, capsys):
    from mission.cli import main
    from mission.log import read_log
    p = env_model(tmp_path / "e2.onnx", {"fieldste.env": "env2"}, layout=3)
    assert main(["demo", "--policy", f"onnx:{p}", "--max-steps", "2", "--out", str(tmp_path / "a")]) == 2
    assert "trained for env env2" in capsys.readouterr().err and not (tmp_path / "a" / "mission.jsonl").exists()
    main(["demo", "--policy", f"onnx:{p}", "--max-steps", "2", "--out", str(tmp_path / "b"), "--allow-other-env"])
    assert "fieldste demo: warning: " in capsys.readouterr().err
    h = read_log(tmp_path / "b" / "mission.jsonl").header
    assert h["config"]["policy"]["allow_other_env"] is True
    assert h["policy"]["allow_other_env"] is True and h["policy"]["model_env"] == "env2"
    assert "asked to run in env lab" in h["policy"]["other_env"]


def test_mission_and_its_check_refuse_a_model_of_another_env_unless_allowed(tmp_path, capsys):
    from mission.cli import main
    p = env_model(tmp_path / "e1.onnx", {"fieldste.env": "env1"}, layout=3)
    cfg = tmp_path / "m.yaml"
    cfg.write_text(f"env: lab\nmax_steps: 2\npolicy:\n  onnx: {p}\n")
    assert main(["mission", "--check", "--config", str(cfg)]) == 1
    out = capsys.readouterr().out
    assert "FAIL policy" in out and "trained for env env1" in out
    assert main(["mission", "--check", "--config", str(cfg), "--allow-other-env"]) == 0
    assert "a model of env env1 run in env lab on purpose" in capsys.readouterr().out
    assert main(["mission", "--config", str(cfg), "--out", str(tmp_path / "r")]) == 2
    assert "trained for env env1" in capsys.readouterr().err
    from mission.log import read_log
    main(["mission", "--config", str(cfg), "--out", str(tmp_path / "s"), "--allow-other-env"])
    capsys.readouterr()
    assert read_log(tmp_path / "s" / "mission.jsonl").header["policy"]["allow_other_env"] is True


def test_a_mission_config_may_allow_another_env(tmp_path):
    from mission.config import default_mission_config
    from mission.demo import override
    from mission.runner import make_mission_policy
    p = env_model(tmp_path / "e1.onnx", {"fieldste.env": "env1"})
    cfg = override(default_mission_config(), {"policy": {"onnx": str(p)}})
    with pytest.raises(PolicyModelError, match="trained for env env1"):
        make_mission_policy(cfg, cfg.env_config())
    cfg = override(default_mission_config(), {"policy": {"onnx": str(p), "allow_other_env": True}})
    pol, info = make_mission_policy(cfg, cfg.env_config())
    assert info["allow_other_env"] is True and info["other_env"] == pol.other_env


def test_a_model_of_an_env_not_embedded_without_its_geometry_is_checked_by_name_only(tmp_path):
    import dataclasses

    from fieldste.onnx_policy import model_geometry
    hall = dataclasses.replace(ENV, name="hall", area_m=(20.0, 12.0), step_m=1.0)
    assert model_geometry({"fieldste.env": "hall"}) == (None, None)
    assert model_geometry({"fieldste.env": "hall", "fieldste.step_m": "1.0"}) == (None, 1.0)
    assert model_geometry({"fieldste.env": "lab"}) == ((8.0, 8.0), 0.5)          # an embedded env's own
    OnnxPolicy(env_model(tmp_path / "hall.onnx", {"fieldste.env": "hall"}), hall)
    with pytest.raises(PolicyModelError, match=r"trained for env hall, asked to run in env lab \(8 m x 8 m, "
                                               r"0.5 m steps\): the env name differs"):
        OnnxPolicy(env_model(tmp_path / "hall.onnx", {"fieldste.env": "hall"}), ENV)


def test_a_recorded_geometry_rounded_in_its_last_digits_still_fits(tmp_path):
    meta = {"fieldste.env": "lab", "fieldste.area_m": "8.0000001,7.9999999", "fieldste.step_m": "0.50000001"}
    OnnxPolicy(env_model(tmp_path / "lab.onnx", meta), ENV)
    with pytest.raises(PolicyModelError, match="the area differs"):
        OnnxPolicy(env_model(tmp_path / "lab.onnx", dict(meta, **{"fieldste.area_m": "8.001,8"})), ENV)
