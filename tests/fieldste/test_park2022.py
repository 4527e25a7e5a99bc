"""The park2022 environment: Park et al. (RA-L 2022)'s test protocol, each difference from Table I pinned."""

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy import integrate
from scipy.stats import norm

from fieldste.benchmarks import scenario_file
from fieldste.config import ConfigError, EnvConfig, from_dict, load_env_config, to_dict
from fieldste.env import BatchSTEEnv
from fieldste.evaluate import compare_episodes, format_park_table, paired_episodes, read_park_results, with_max_steps
from fieldste.features import normalise_particles
from fieldste.filter import (
    ParticleFilter,
    converged,
    history_loglik,
    history_width,
    park_normalised_std,
    prior_bounds,
    sample_prior,
)
from fieldste.scenarios import Scenario, generate_scenarios, read_scenarios
from fieldste.sensor import (
    measure,
    measure_wind,
    park_log_likelihood,
    park_log_likelihood_quadrature,
    park_max_log_likelihood,
    sample_park_truncated,
    wind_rng,
)
from mission.cli import main

PARK = load_env_config("park2022")
LOW = load_env_config("park2022_low_noise")
SC = Scenario((30.0, 30.0), (10.0, 50.0), 2000.0, 1000.0, 10.0, 2.0, 310.0, 4)


def _direct_log_density(z, c, se, b, offset):
    """log p(z | C = c) of the redraw generator by adaptive quadrature over c1 (the reference)."""
    cp = max(c - offset, 0.0)
    f = lambda c1: norm.pdf(c1, cp, se) * norm.pdf(z, c1, b * c1) if c1 > 0 else 0.0  # noqa: E731
    pts = sorted({cp, z, 0.5 * (cp + z)} - {0.0})
    edges = [0.0] + pts + [max(pts) * 2 + 10 * se]
    v = sum(integrate.quad(f, lo, hi, limit=400, epsabs=0.0, epsrel=1e-10)[0] for lo, hi in zip(edges, edges[1:]))
    v += integrate.quad(f, edges[-1], np.inf, limit=200)[0]
    return math.log(v) - norm.logcdf(cp / se) - norm.logcdf(1.0 / b) if v > 0 else -np.inf


# ------------------------------------------------------------------------------------------------ configs
def test_park2022_config_is_their_setup():
    for cfg, se, sm in ((PARK, 0.2, 0.1), (LOW, 0.1, 0.05)):
        assert cfg.area_m == (60.0, 60.0) and cfg.step_m == 4.0 and cfg.max_steps == 300
        p = cfg.plume
        assert (p.q_mg_s, p.tau_s, p.D_m2_s, p.V_m_s, p.chi_deg) == (
            (1000.0, 3000.0), (500.0, 1500.0), (5.0, 15.0), (0.0, 4.0), (0.0, 360.0))
        assert p.source_margin_m == 12.0 and p.min_start_distance_m == 18.0
        s = cfg.sensor
        assert (s.model, s.truth_offset, s.sigma_env, s.beta, s.clip_at_zero) == ("park_truncated", 0.2, se, sm, False)
        f = cfg.filter
        assert f.n_particles == 2000 and f.prior_q_mg_s == (0.0, 5000.0)
        assert f.stop_rule == "park_normalised" and f.stop_normalised == 0.05 and cfg.success_radius_m == 1.0
        assert (cfg.wind_noise.angle_deg, cfg.wind_noise.speed_m_s) == (5.0, 0.1)


def test_table_one_envs_keep_their_defaults():
    for name in ("env1", "env2", "lab"):
        cfg = load_env_config(name)
        assert cfg.sensor.model == "gaussian" and cfg.sensor.truth_offset == 0.0
        assert cfg.filter.stop_rule == "xy_std" and cfg.filter.prior_q_mg_s is None
        assert not cfg.wind_noise.enabled and history_width(cfg) == 3
        assert cfg.plume.source_margin_m == 0.0 and cfg.plume.min_start_distance_m == 0.0
        lo, hi = prior_bounds(cfg)
        assert (lo[2], hi[2]) == cfg.plume.q_mg_s


@pytest.mark.parametrize("base,section,key,value,message", [
    ("env1", "sensor", "truth_offset", 0.2, r"sensor\.truth_offset: only the park_truncated model"),
    ("park2022", "filter", "stop_rule", "trace", r"filter\.stop_rule: 'trace' is not allowed; choose one of"),
    ("park2022", "filter", "prior_q_mg_s", [5000.0, 0.0], r"filter\.prior_q_mg_s: low 5000\.0 is greater than high"),
    ("park2022", "sensor", "model", "poisson", r"sensor\.model: 'poisson' is not allowed"),
    ("park2022", "sensor", "clip_at_zero", True, r"sensor\.clip_at_zero: the park_truncated model never reads"),
    ("park2022", "plume", "source_margin_m", 30.0, r"plume\.source_margin_m: 30\.0 leaves no room"),
    ("park2022", "wind_noise", "angle_deg", -1.0, r"wind_noise\.angle_deg: -1\.0 is out of range"),
])
def test_park_options_are_validated_with_the_key_path(base, section, key, value, message):
    d = to_dict(load_env_config(base))
    d[section][key] = value
    with pytest.raises(ConfigError, match=message):
        from_dict(EnvConfig, d)


def test_their_test_set_lies_inside_the_park2022_area_and_ranges():
    scs = read_scenarios(scenario_file("park2022"))
    assert len(scs) == 1000
    for sc in scs:
        sc.check_inside(PARK)
        assert 12.0 <= min(sc.source_xy_m) and max(sc.source_xy_m) <= 48.0
        assert math.dist(sc.source_xy_m, sc.start_xy_m) >= 36.0


def test_training_scenarios_keep_the_source_inside_the_margin_and_the_start_far_enough():
    scs = generate_scenarios(PARK, 400, 0)
    src = np.array([s.source_xy_m for s in scs])
    start = np.array([s.start_xy_m for s in scs])
    assert src.min() >= 12.0 and src.max() <= 48.0
    assert np.linalg.norm(src - start, axis=1).min() >= 18.0
    assert generate_scenarios(PARK, 400, 0) == scs
    # env1's draws are untouched by the new options
    env1 = load_env_config("env1")
    assert generate_scenarios(env1, 5, 3)[0].source_xy_m == tuple(
        float(v) for v in np.random.default_rng(3).uniform(0, 60, 2))


# ------------------------------------------------------------------------------------------------ sensor
def test_park_generator_redraws_until_nothing_is_negative():
    rng = np.random.default_rng(0)
    c = np.concatenate([np.zeros(20_000), np.full(20_000, 0.2), np.full(20_000, 5.2)])
    z = sample_park_truncated(c, 0.2, 0.1, 0.2, rng)
    assert z.shape == c.shape and (z >= 0).all()
    far = z[:40_000]     # C' = 0: c1 is half-normal, z = c1 (1 + 0.1 eps)
    assert far.mean() == pytest.approx(0.2 * math.sqrt(2 / math.pi), rel=0.02)
    near = z[40_000:]    # C' = 5: no truncation, mean 5, var 0.2^2 + 0.1^2 (5^2 + 0.2^2)
    assert near.mean() == pytest.approx(5.0, abs=0.01)
    assert near.std() == pytest.approx(math.sqrt(0.04 + 0.01 * (25 + 0.04)), rel=0.02)
    again = sample_park_truncated(c, 0.2, 0.1, 0.2, np.random.default_rng(0))
    np.testing.assert_array_equal(z, again)


@pytest.mark.parametrize("c", [0.0, 0.35, 1.2, 6.0, 60.0])
def test_park_likelihood_is_the_density_of_the_generator(c):
    se, b, off = 0.2, 0.1, 0.2
    z = sample_park_truncated(np.full(100_000, c), se, b, off, np.random.default_rng(1))
    hi = z.max() * 1.5 + 1.0
    grid = np.linspace(0.0, hi, 20_001)
    dens = np.exp(park_log_likelihood(grid, c, se, b, off))
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(grid))])
    assert cdf[-1] == pytest.approx(1.0, abs=5e-3)                    # a density: integrates to one
    emp = np.searchsorted(np.sort(z), grid, side="right") / z.size
    assert np.abs(cdf - emp).max() < 0.01                              # and the generator's (KS distance)


def test_park_likelihood_models_the_offset_and_the_truncation_not_a_plain_gaussian():
    # far from the plume (C below the 0.2 offset) a reading of 0.05 is likely; a Gaussian N(C, 0.2) at C = 0.1
    # would rate 0.05 and 0.15 alike, the truncated model does not (c1 >= 0 piles mass near zero)
    ll = park_log_likelihood(np.array([0.05, 0.15, 0.6]), 0.1, 0.2, 0.1, 0.2)
    assert ll[0] > ll[1] > ll[2]
    assert park_log_likelihood(0.1, 0.0, 0.2, 0.1, 0.2) == pytest.approx(park_log_likelihood(0.1, 0.2, 0.2, 0.1, 0.2))


@pytest.mark.parametrize("se,b", [(0.2, 0.1), (0.1, 0.05)])
def test_park_likelihood_table_matches_direct_integration(se, b):
    worst_body, worst_tail = 0.0, 0.0
    for z in (1e-3, 0.05, 0.2, 0.5, 1.0, 3.0, 20.0, 150.0):
        for c in (0.0, 0.25, 0.5, 1.0, 3.0, 20.0, 150.0):
            ref = _direct_log_density(z, c, se, b, 0.2)
            if ref < -40:
                continue
            got = float(park_log_likelihood(z, c, se, b, 0.2))
            quad = float(park_log_likelihood_quadrature(z, c, se, b, 0.2))
            assert abs(got - quad) < 0.01
            if ref > -10:
                worst_body = max(worst_body, abs(got - ref))
            else:
                worst_tail = max(worst_tail, abs(got - ref))
    assert worst_body < 0.01     # where weights are decided
    assert worst_tail < 0.5      # far tails (log p < -10): already negligible weights


@pytest.mark.parametrize("se,b", [(0.2, 0.1), (0.1, 0.05)])
def test_park_likelihood_never_exceeds_its_bound(se, b):
    z = np.concatenate([[0.0, 1e-6], np.geomspace(1e-4, 1500, 400)])[:, None]
    c = np.concatenate([[0.0], np.geomspace(1e-3, 1500, 300)])[None, :]
    assert park_log_likelihood(z, c, se, b, 0.2).max() <= park_max_log_likelihood(se, b)


def test_measure_dispatches_on_the_sensor_model():
    rng = np.random.default_rng(5)
    zp = measure(np.zeros(2000), PARK.sensor, rng)
    assert (zp >= 0).all()
    env1 = load_env_config("env1")
    zg = measure(np.zeros(2000), env1.sensor, np.random.default_rng(5))
    assert (zg < 0).any()


def test_wind_readings_are_uniform_within_five_degrees_and_a_tenth_and_seeded():
    g = wind_rng(7)
    r = np.array([measure_wind(2.0, 1.0, PARK.wind_noise, g) for _ in range(4000)])
    assert np.abs(r[:, 0] - 2.0).max() <= 0.1 and np.abs(r[:, 1] - 1.0).max() <= math.radians(5.0)
    assert r[:, 0].std() == pytest.approx(0.2 / math.sqrt(12), rel=0.05)
    assert r[:, 1].std() == pytest.approx(math.radians(10.0) / math.sqrt(12), rel=0.05)
    g2 = wind_rng(7)
    assert [measure_wind(2.0, 1.0, PARK.wind_noise, g2) for _ in range(3)] == [tuple(v) for v in r[:3]]
    assert measure_wind(0.05, 0.0, PARK.wind_noise, np.random.default_rng(0))[0] >= 0.0


# ------------------------------------------------------------------------------------------------ filter
def test_q_prior_is_decoupled_from_the_scenario_range():
    lo, hi = prior_bounds(PARK)
    assert lo.tolist() == [0.0, 0.0, 0.0] and hi.tolist() == [60.0, 60.0, 5000.0]
    th = sample_prior(PARK, (20_000,), np.random.default_rng(0))
    assert th[:, 2].min() < 1000.0 and th[:, 2].max() > 3000.0
    # the features normalise q over the prior box, so it still maps onto [0, 1]
    u = normalise_particles(np.array([[30.0, 15.0, 2500.0]]), PARK)
    np.testing.assert_allclose(u, [[0.5, 0.25, 0.5]])


def test_park_normalised_stop_rule_uses_the_prior_box():
    cov = np.diag([0.6**2 * 3600, 0.0, 0.0])[None]           # std_x 0.6 of... no: var_x / 60^2 = 0.36
    assert park_normalised_std(cov, PARK)[0] == pytest.approx(0.6)
    cov = np.diag([1.5**2, 1.5**2, 150.0**2])[None]           # 1.5 m and 150 mg/s: sqrt(2 * 0.025^2 + 0.03^2)
    assert park_normalised_std(cov, PARK)[0] == pytest.approx(math.sqrt(2 * 0.025**2 + 0.03**2))
    many = np.array([2000])
    assert converged(cov, many, PARK)[0]                       # 0.047 < 0.05: converged at 1.5 m std
    assert not converged(cov, many, load_env_config("env1"))[0]  # the xy_std rule (0.1 m) is not
    wide = np.diag([1.5**2, 1.5**2, 250.0**2])[None]
    assert not converged(wide, many, PARK)[0]                  # the q spread counts too
    assert not converged(cov, np.array([10]), PARK)[0]         # and the distinct-particle guard stays


def test_history_keeps_the_wind_each_reading_was_taken_under():
    cfg = dataclasses.replace(PARK, filter=dataclasses.replace(PARK.filter, n_particles=300))
    pf = ParticleFilter.for_scenario(cfg, SC, np.random.default_rng(0))
    g = wind_rng(SC.seed)
    noise = np.random.default_rng(SC.seed)
    winds = []
    for k in range(6):
        x, y = 30.0 + 3.0 * k, 20.0
        winds.append(measure_wind(SC.V_m_s, SC.chi_rad, cfg.wind_noise, g))
        pf.set_wind(*winds[-1])
        pf.update(x, y, float(measure(SC.concentration(x, y), cfg.sensor, noise)))
    hist = pf.state.hist[0, :pf.n_measurements]
    assert hist.shape[1] == 5
    np.testing.assert_array_equal(hist[:, 3:], np.array(winds))
    # the cached log-likelihood is that of each reading under its own wind, not under the latest one
    np.testing.assert_allclose(pf.state.loglik[0], history_loglik(pf.particles, hist, pf.plume, cfg.sensor),
                               rtol=1e-9, atol=1e-9)
    latest = history_loglik(pf.particles, hist[:, :3], pf.plume, cfg.sensor)
    assert np.abs(latest - pf.state.loglik[0]).max() > 1e-3


# ------------------------------------------------------------------------------------------------ env, evaluation
def test_batch_env_measures_with_the_park_generator_and_a_fresh_wind_each_step():
    cfg = dataclasses.replace(PARK, filter=dataclasses.replace(PARK.filter, n_particles=200))
    env = BatchSTEEnv(cfg, 2, seed=0, autoreset=False, reward="sparse")
    env.reset(scenarios=[SC, SC])
    seen = [env.plume.chi_rad.copy()]
    for _ in range(3):
        env.step(np.array([0.0, np.pi / 2]))
        seen.append(env.plume.chi_rad.copy())
    seen = np.array(seen)
    assert np.abs(seen - SC.chi_rad).max() <= math.radians(5.0)
    assert len(np.unique(seen[:, 0])) == 4                      # redrawn at every reading
    z = env.state.hist[:, : int(env.state.n_meas[0]), 2]
    assert (z >= 0).all()


def test_max_steps_override_keeps_everything_else():
    cfg = with_max_steps(PARK, 150)
    assert cfg.max_steps == 150 and dataclasses.replace(cfg, max_steps=300) == PARK
    assert with_max_steps(PARK, None) is PARK
    with pytest.raises(ConfigError, match="--max-steps must be >= 1"):
        with_max_steps(PARK, 0)


def _fake_summary(success, steps):
    return {"episodes_detail": [{"success": s, "steps": n} for s, n in zip(success, steps)]}


def test_compare_episodes_counts_agreement_episode_by_episode():
    ours = _fake_summary([True, True, False, False, True], [10, 20, 150, 150, 30])
    theirs = {"success": [True, False, True, False, True], "steps": [14, 150, 40, 150, 50]}
    c = compare_episodes(ours, theirs)
    assert (c["both"], c["only_ours"], c["only_theirs"], c["neither"]) == (2, 1, 1, 1)
    assert c["mean_steps_both_ours"] == 20.0 and c["mean_steps_both_theirs"] == 32.0
    assert c["success_rate_ours"] == 0.6 and c["success_rate_theirs"] == 0.6


def test_paired_episodes_compares_search_length_only_where_both_policies_succeed():
    def run(policy, success, steps):
        return {"policy": policy, "episodes_detail": [{"success": s, "steps": n, "travel_m": 2.0 * n}
                                                      for s, n in zip(success, steps)]}
    a = run("onnx:m.onnx", [True, True, False, True], [10, 30, 300, 50])
    b = run("infotaxis", [True, False, True, True], [20, 300, 60, 40])
    p = paired_episodes(a, b)
    assert (p["both"], p["only_a"], p["only_b"], p["neither"]) == (2, 1, 1, 0)
    assert (p["mean_steps_both_a"], p["mean_steps_both_b"]) == (30.0, 30.0)       # episodes 0 and 3 only
    assert (p["mean_travel_both_a_m"], p["mean_travel_both_b_m"]) == (60.0, 60.0)
    assert paired_episodes(a, run("x", [False] * 4, [300] * 4))["mean_steps_both_a"] is None
    assert p["mcnemar_p"] == 1.0                                                   # one each way: no evidence
    assert paired_episodes(a, a)["mcnemar_p"] == 1.0                               # no discordant episode
    nine = run("a", [True] * 9 + [False], [1] * 10), run("b", [False] * 9 + [True], [1] * 10)
    # 9 vs 1 discordant episodes: P(X <= 1) + P(X >= 9) for X ~ B(10, 1/2)
    assert paired_episodes(*nine)["mcnemar_p"] == pytest.approx(2 * 11 / 2 ** 10)
    with pytest.raises(ValueError, match="4 vs 3 episodes"):
        paired_episodes(a, run("x", [True] * 3, [1] * 3))


def test_their_results_file_is_read_and_a_bad_one_is_named(tmp_path):
    from scipy.io import savemat
    p = tmp_path / "test_data.mat"
    savemat(p, {"steps_list": [12, 150, 30], "episode_reward_list": [100.0, 0.0, 101.0], "sim_time": [0.1] * 3})
    assert read_park_results(p) == {"success": [True, False, True], "steps": [12, 150, 30]}
    bad = tmp_path / "other.mat"
    savemat(bad, {"steps": [1]})
    with pytest.raises(ConfigError, match=r"other\.mat: missing \['steps_list', 'episode_reward_list'\]"):
        read_park_results(bad)
    with pytest.raises(ConfigError, match="Park results file not found"):
        read_park_results(tmp_path / "none.mat")


def test_evaluate_cli_runs_park2022_with_a_step_limit_and_compares(tmp_path, capsys):
    from scipy.io import savemat
    sc = tmp_path / "s.jsonl"
    sc.write_text(SC.to_json() + "\n" + dataclasses.replace(SC, seed=5, start_xy_m=(50.0, 10.0)).to_json() + "\n")
    mat = tmp_path / "theirs.mat"
    savemat(mat, {"steps_list": [5, 5], "episode_reward_list": [100.0, 0.0]})
    out = tmp_path / "e.json"
    assert main(["evaluate", "--env", "park2022", "--policy", "entrotaxis", "--headings", "4", "--max-steps", "5",
                 "--scenarios", str(sc), "--episodes", "2", "--no-progress", "--json", str(out),
                 "--compare", str(mat)]) == 0
    d = json.loads(out.read_text())
    assert d["max_steps"] == 5 and d["step_m"] == 4.0 and d["headings"] == 4
    assert all(e["steps"] <= 5 for e in d["episodes_detail"])
    assert d["compare"]["episodes"] == 2 and d["compare"]["file"] == str(mat)
    text = capsys.readouterr().out
    assert "Park et al.'s counterpart" in text and "DDPG-GRU + GMM3 (Park et al. 2022)" in text
    assert "episode by episode vs" in text
    assert main(["evaluate", "--env", "park2022", "--compare", str(tmp_path / "no.mat"), "--episodes", "1",
                 "--no-progress"]) == 2
    assert "Park results file not found" in capsys.readouterr().err


def test_park_table_puts_each_run_beside_its_counterpart():
    s = {"env": "park2022", "policy": "infotaxis", "headings": 16, "max_steps": 150, "success_rate": 0.9,
         "episodes_detail": [{"success": True, "steps": 30}, {"success": False, "steps": 150}]}
    text = format_park_table([s])
    assert "| infotaxis, 16 headings (park2022, fieldste) | 90.0" in text
    assert "infotaxis, 16 headings: 79.8 % / 46.6" in text


def test_park2022_json_is_the_same_with_any_number_of_workers():
    from fieldste.evaluate import evaluate
    scs = [SC, dataclasses.replace(SC, seed=5, start_xy_m=(50.0, 10.0))]

    def run(workers):
        d = evaluate("park2022", "infotaxis", scs, 3, workers=workers, progress=False, chunk=1, max_steps=4)
        d.pop("decision_ms")
        return [{k: v for k, v in e.items() if k != "decision_ms_median"} for e in d.pop("episodes_detail")], d

    assert run(1) == run(2)


def test_a_measured_wind_above_the_range_still_maps_inside_the_unit_feature():
    from fieldste.features import wind_feature
    from fieldste.filter import PlumeParams
    top = PlumeParams(np.ones(1), np.ones(1), np.array([4.1]), np.array([0.3]))
    assert np.linalg.norm(wind_feature(top, PARK)[0]) == pytest.approx(1.0)
    env1 = load_env_config("env1")
    five = PlumeParams(np.ones(1), np.ones(1), np.array([5.0]), np.array([0.3]))
    assert np.linalg.norm(wind_feature(five, env1)[0]) == pytest.approx(1.0)   # Table I envs unchanged
