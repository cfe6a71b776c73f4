"""How many CPUs the optional second processes may use: hand-computed cases."""

from pipeline.cpu import idle_cpus, spare


def test_spare_cpus_count_the_caller_as_one_of_the_runnable_tasks():
    assert spare(cpus=2, running=1, at_most=2) == 2  # only the caller runs: both cores
    assert spare(cpus=2, running=2, at_most=2) == 1  # one other task: one core left
    assert spare(cpus=2, running=5, at_most=2) == 1  # busy: never fewer than one
    assert spare(cpus=8, running=2, at_most=2) == 2  # never more than asked
    assert spare(cpus=8, running=4, at_most=6) == 5


def test_idle_cpus_is_within_its_bounds():
    assert 1 <= idle_cpus(2) <= 2 and idle_cpus(1) == 1
