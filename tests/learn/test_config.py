"""The training config: Table II defaults, the embedded YAML, strict loading (no torch needed)."""

from __future__ import annotations

import pytest

from fieldste.config import ConfigError
from fieldste.learn.config import (
    TRAIN_CONFIG_DIR,
    VARIANTS,
    TrainConfig,
    load_train_config,
    variant_curiosity,
    variant_reward,
)


def _resume_changeable() -> tuple:
    """The trainer's keys that may change on --resume (the trainer imports torch: without it, skip)."""
    pytest.importorskip("torch", reason="fieldste.learn.trainer needs torch (the train extra; Python >= 3.10)")
    from fieldste.learn.trainer import RESUME_CHANGEABLE
    return RESUME_CHANGEABLE


def test_defaults_are_table_ii():
    c = TrainConfig()
    assert (c.hidden1, c.hidden2, c.lr, c.curiosity_lr, c.buffer_size, c.batch_size) == (256, 64, 3e-4, 1e-4,
                                                                                         100_000, 256)
    assert (c.curiosity_epsilon, c.gamma, c.tau, c.eta) == (0.2, 0.99, 0.005, 2.5)


def test_open_choices_defaults():
    c = TrainConfig()
    assert c.action == "direction" and c.action_dim == 2
    assert c.entropy_target == -2.0  # target entropy = -(action dimension)
    assert c.updates_per_step == 0.125 and c.warmup_steps == 5000 and c.warmup_policy == "random"
    assert c.n_particles == 2000 and c.envs == 16
    assert c.intrinsic_norm is True
    assert TrainConfig(action="heading").entropy_target == -1.0
    assert TrainConfig(action="wrapped").entropy_target == -1.0 and TrainConfig(action="wrapped").action_dim == 2


def test_embedded_yaml_equals_the_defaults():
    assert load_train_config(str(TRAIN_CONFIG_DIR / "train.yaml")) == TrainConfig()
    assert load_train_config("train") == TrainConfig()


def test_unknown_key_names_the_file_and_key(tmp_path):
    p = tmp_path / "t.yaml"
    p.write_text("hidden1: 128\nlearning_rate: 0.1\n")
    with pytest.raises(ConfigError, match=r"t\.yaml.*learning_rate"):
        load_train_config(str(p))


def test_out_of_range_and_bad_choice_are_rejected(tmp_path):
    p = tmp_path / "t.yaml"
    p.write_text("gamma: 1.5\n")
    with pytest.raises(ConfigError, match=r"gamma.*out of range"):
        load_train_config(str(p))
    p.write_text("action: angle\n")
    with pytest.raises(ConfigError, match=r"action.*choose one of"):
        load_train_config(str(p))
    p.write_text("batch_size: 512\nbuffer_size: 100\n")
    with pytest.raises(ConfigError, match="batch_size"):
        load_train_config(str(p))


def test_missing_config_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="nope.yaml"):
        load_train_config(str(tmp_path / "nope.yaml"))


def test_variants_are_reward_times_curiosity():
    table = {v: (variant_reward(v), variant_curiosity(v)) for v in VARIANTS}
    assert table == {"sac": ("sparse", False), "ig-sac": ("active", False), "c-sac": ("sparse", True),
                     "cig-sac": ("active", True)}
    with pytest.raises(ConfigError, match="variant"):
        variant_reward("ppo")


def test_the_floor_config_is_the_shipped_config_with_a_cloning_floor():
    """train-floor.yaml repeats train-shipped.yaml (the loader has no inheritance): the two may differ only in
    bc_floor, so the env2 model's config cannot drift from the other shipped models'."""
    import dataclasses
    shipped = load_train_config(str(TRAIN_CONFIG_DIR / "train-shipped.yaml"))
    floor = load_train_config(str(TRAIN_CONFIG_DIR / "train-floor.yaml"))
    assert (shipped.bc_floor, floor.bc_floor) == (0.0, 0.5)
    assert dataclasses.replace(floor, bc_floor=0.0) == shipped


def test_the_lookahead_config_is_the_floor_config_with_the_lookahead_features():
    """train-lookahead.yaml repeats train-floor.yaml and differs only in ``lookahead`` (feature layout 3)."""
    import dataclasses
    floor = load_train_config(str(TRAIN_CONFIG_DIR / "train-floor.yaml"))
    la = load_train_config(str(TRAIN_CONFIG_DIR / "train-lookahead.yaml"))
    assert (floor.lookahead, la.lookahead) == (False, True)
    assert dataclasses.replace(la, lookahead=False) == floor


def test_the_average_config_is_the_lookahead_config_with_an_averaged_actor():
    """train-average.yaml repeats train-lookahead.yaml and differs only in ``actor_average`` (5e-5; default 0)."""
    import dataclasses
    la = load_train_config(str(TRAIN_CONFIG_DIR / "train-lookahead.yaml"))
    avg = load_train_config(str(TRAIN_CONFIG_DIR / "train-average.yaml"))
    assert (la.actor_average, avg.actor_average) == (0.0, 5e-5)
    assert dataclasses.replace(avg, actor_average=0.0) == la


def test_the_np2000_fine_tuning_config_is_the_average_config_at_the_evaluation_filter():
    """train-finetune-np2000.yaml repeats train-average.yaml and differs only in ``n_particles`` (2000, the envs'
    evaluation filter, instead of 500)."""
    import dataclasses

    avg = load_train_config(str(TRAIN_CONFIG_DIR / "train-average.yaml"))
    ft = load_train_config(str(TRAIN_CONFIG_DIR / "train-finetune-np2000.yaml"))
    assert (avg.n_particles, ft.n_particles) == (500, 2000)
    assert dataclasses.replace(ft, n_particles=500) == avg


def test_the_symmetry_config_is_the_average_config_with_symmetry_augmentation():
    """train-symmetry.yaml repeats train-average.yaml and differs only in ``symmetry_augment`` (on)."""
    import dataclasses

    avg = load_train_config(str(TRAIN_CONFIG_DIR / "train-average.yaml"))
    sym = load_train_config(str(TRAIN_CONFIG_DIR / "train-symmetry.yaml"))
    assert (avg.symmetry_augment, sym.symmetry_augment) == (False, True)
    assert dataclasses.replace(sym, symmetry_augment=False) == avg


def test_the_step_cost_config_is_the_sac_phase_config_with_a_cost_per_step():
    """train-step-cost.yaml repeats train-sac-phase.yaml and differs only in ``step_cost`` (0.1, not 0): with gamma
    0.99 a search that never converges is priced at 0.1 / (1 - 0.99) = 10, the success reward."""
    import dataclasses

    sac = load_train_config(str(TRAIN_CONFIG_DIR / "train-sac-phase.yaml"))
    cost = load_train_config(str(TRAIN_CONFIG_DIR / "train-step-cost.yaml"))
    assert (sac.step_cost, cost.step_cost) == (0.0, 0.1)
    assert dataclasses.replace(cost, step_cost=0.0) == sac
    assert cost.step_cost / (1 - cost.gamma) == pytest.approx(10.0)


def test_the_low_floor_config_is_the_step_cost_config_with_a_fifth_of_the_cloning_floor():
    """train-step-cost-low-floor.yaml repeats train-step-cost.yaml and differs only in ``bc_floor`` (0.1, not 0.5),
    a key that may change on --resume, so a step-cost run can continue under it."""
    import dataclasses

    RESUME_CHANGEABLE = _resume_changeable()
    cost = load_train_config(str(TRAIN_CONFIG_DIR / "train-step-cost.yaml"))
    low = load_train_config(str(TRAIN_CONFIG_DIR / "train-step-cost-low-floor.yaml"))
    assert (cost.bc_floor, low.bc_floor) == (0.5, 0.1)
    assert dataclasses.replace(low, bc_floor=0.5) == cost
    assert "bc_floor" in RESUME_CHANGEABLE
    assert low.bc_weight_at(10**6) == pytest.approx(0.1)


def test_the_high_step_cost_config_is_the_low_floor_config_at_three_times_the_cost_per_step():
    """train-step-cost-high.yaml repeats train-step-cost-low-floor.yaml and differs only in ``step_cost`` (0.3, not
    0.1): a search that never converges is priced at 30, three times the success reward. ``step_cost`` may not change
    on --resume, so the config is for a warm start (--init-from)."""
    import dataclasses

    RESUME_CHANGEABLE = _resume_changeable()
    low = load_train_config(str(TRAIN_CONFIG_DIR / "train-step-cost-low-floor.yaml"))
    high = load_train_config(str(TRAIN_CONFIG_DIR / "train-step-cost-high.yaml"))
    assert (low.step_cost, high.step_cost) == (0.1, 0.3)
    assert dataclasses.replace(high, step_cost=0.1) == low
    assert "step_cost" not in RESUME_CHANGEABLE
    assert high.step_cost / (1 - high.gamma) == pytest.approx(30.0)


def test_the_no_floor_config_is_the_low_floor_config_without_a_cloning_floor():
    """train-step-cost-no-floor.yaml repeats train-step-cost-low-floor.yaml and differs only in ``bc_floor`` (0, not
    0.1), a key that may change on --resume: past the cloning decay the actor loss is pure SAC (eq. 27)."""
    import dataclasses

    RESUME_CHANGEABLE = _resume_changeable()
    low = load_train_config(str(TRAIN_CONFIG_DIR / "train-step-cost-low-floor.yaml"))
    none = load_train_config(str(TRAIN_CONFIG_DIR / "train-step-cost-no-floor.yaml"))
    assert (low.bc_floor, none.bc_floor) == (0.1, 0.0)
    assert dataclasses.replace(none, bc_floor=0.1) == low
    assert "bc_floor" in RESUME_CHANGEABLE
    assert none.bc_weight_at(10**6) == 0.0
    assert none.bc_weight_at(0) == pytest.approx(none.bc_weight)


def test_the_explore_config_is_the_low_floor_config_at_a_target_entropy_of_a_23_degree_std():
    """train-explore.yaml repeats train-step-cost-low-floor.yaml and differs only in ``target_entropy`` (0.5, not the
    default -1): a 1-D Gaussian of entropy 0.5 has a std of 0.40 rad, 23 degrees (at -1: 0.089 rad, 5 degrees)."""
    import dataclasses
    import math

    low = load_train_config(str(TRAIN_CONFIG_DIR / "train-step-cost-low-floor.yaml"))
    explore = load_train_config(str(TRAIN_CONFIG_DIR / "train-explore.yaml"))
    assert (low.target_entropy, explore.target_entropy) == (None, 0.5)
    assert dataclasses.replace(explore, target_entropy=None) == low

    def std(h):
        return math.exp(h) / math.sqrt(2 * math.pi * math.e)

    assert math.degrees(std(0.5)) == pytest.approx(23.0, abs=0.5)
    assert math.degrees(std(-1.0)) == pytest.approx(5.1, abs=0.1)


def test_the_sac_phase_config_is_the_symmetry_config_at_twice_the_update_ratio():
    """train-sac-phase.yaml repeats train-symmetry.yaml and differs only in ``updates_per_step`` (0.5, not 0.25), so
    the cloning weight reaches its floor after half the env-steps."""
    import dataclasses

    sym = load_train_config(str(TRAIN_CONFIG_DIR / "train-symmetry.yaml"))
    sac = load_train_config(str(TRAIN_CONFIG_DIR / "train-sac-phase.yaml"))
    assert (sym.updates_per_step, sac.updates_per_step) == (0.25, 0.5)
    assert dataclasses.replace(sac, updates_per_step=0.25) == sym
    assert sac.bc_weight_at(180_000) == sac.bc_floor == 0.5


def test_the_centred_config_is_the_low_floor_config_with_the_intrinsic_reward_less_its_mean():
    """train-centred.yaml repeats train-step-cost-low-floor.yaml and differs only in ``intrinsic_center``: in the
    low-floor run curiosity paid eta x 0.156 = 0.39 per step against the 0.1 step cost (docs/conventions.md)."""
    import dataclasses

    low = load_train_config(str(TRAIN_CONFIG_DIR / "train-step-cost-low-floor.yaml"))
    centred = load_train_config(str(TRAIN_CONFIG_DIR / "train-centred.yaml"))
    assert (low.intrinsic_center, centred.intrinsic_center) == (False, True)
    assert dataclasses.replace(centred, intrinsic_center=False) == low
    assert low.step_cost == 0.1 and low.eta == 2.5 and not low.intrinsic_norm


def test_the_centred_explore_config_is_the_centred_config_at_the_explore_configs_target_entropy():
    import dataclasses

    centred = load_train_config(str(TRAIN_CONFIG_DIR / "train-centred.yaml"))
    explore = load_train_config(str(TRAIN_CONFIG_DIR / "train-explore.yaml"))
    both = load_train_config(str(TRAIN_CONFIG_DIR / "train-centred-explore.yaml"))
    assert dataclasses.replace(both, target_entropy=None) == centred
    assert dataclasses.replace(both, intrinsic_center=False) == explore
