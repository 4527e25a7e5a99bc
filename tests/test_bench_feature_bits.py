"""bench/feature_bits.py: the bit-for-bit record that a decision-path change is checked against."""

import numpy as np

from tests.bench_scripts import load_bench


def test_the_record_repeats_bit_for_bit_and_compare_names_a_changed_array(tmp_path):
    fb = load_bench("feature_bits")
    a, b = fb.record(envs=("lab",), n=3), fb.record(envs=("lab",), n=3)
    assert {"lab_b1", "lab_batch", "lab_guard_0", "lab_logsumexp", "lab_subsample"} <= set(a)
    assert a["lab_b1"].shape[0] == 9                       # a cold start and two warm steps per belief
    assert fb.differing(a, b) == []
    b["lab_b1"] = np.nextafter(b["lab_b1"], np.float32(np.inf))   # one ulp
    del b["lab_guard_2"]
    assert fb.differing(a, b) == ["lab_b1", "lab_guard_2"]
    np.savez(tmp_path / "a.npz", **a)
    np.savez(tmp_path / "b.npz", **b)
    assert fb.main(["compare", str(tmp_path / "a.npz"), str(tmp_path / "a.npz")]) == 0
    assert fb.main(["compare", str(tmp_path / "a.npz"), str(tmp_path / "b.npz")]) == 1
