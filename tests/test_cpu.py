"""How many CPUs the optional second processes may use: hand-computed cases."""

from pipeline.cpu import idle_cpus, spare


def test_spare_cpus_are_those_no_other_process_runs_on():
    assert spare(cpus=2, others=0, at_most=2) == 2  # only this process runs: both cores
    assert spare(cpus=2, others=1, at_most=2) == 1  # one other task: one core left
    assert spare(cpus=2, others=5, at_most=2) == 1  # busy: never fewer than one
    assert spare(cpus=8, others=1, at_most=2) == 2  # never more than asked
    assert spare(cpus=8, others=3, at_most=6) == 5


def test_idle_cpus_is_within_its_bounds():
    assert 1 <= idle_cpus(2) <= 2 and idle_cpus(1) == 1
