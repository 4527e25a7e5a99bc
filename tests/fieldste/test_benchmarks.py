"""The shipped benchmark scenario sets (fieldste/benchmarks/): present in the package, unchanged, loadable."""

from __future__ import annotations

import hashlib

import pytest

from fieldste.benchmarks import BENCHMARKS, scenario_file
from fieldste.config import load_env_config
from fieldste.evaluate import load_scenarios_for
from fieldste.scenarios import read_scenarios

PARK2022_SHA256 = "e412485cf03888eedfd42bc01e45c9045db97055516eedb463ac711d9acd15c3"


def test_park2022_is_the_documented_file_of_1000_scenarios_inside_table_one():
    p = scenario_file("park2022")
    assert hashlib.sha256(p.read_bytes()).hexdigest() == PARK2022_SHA256
    readme = (p.parent / "README.md").read_text()
    assert PARK2022_SHA256 in readme and "mkpark2017/gym_ste_v2" in readme
    scs = read_scenarios(p)
    assert len(scs) == 1000
    cfg = load_env_config("env1")
    for sc in scs:
        sc.check_inside(cfg)


def test_a_benchmark_name_resolves_and_an_unknown_one_is_a_path():
    assert BENCHMARKS == ("park2022",)
    assert len(load_scenarios_for("env1", None, 0, "park2022")) == 1000
    assert len(load_scenarios_for("env1", 5, 0, "park2022")) == 5
    with pytest.raises(Exception, match="scenario file not found: park2023"):
        load_scenarios_for("env1", None, 0, "park2023")
    with pytest.raises(KeyError, match="unknown benchmark"):
        scenario_file("park2023")
