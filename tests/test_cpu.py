"""How many CPUs the optional second processes may use: hand-computed cases."""

from pipeline.run.cpu import idle_cpus, spare


def test_spare_cpus_are_those_no_other_process_runs_on():
    assert spare(cpus=2, others=0, at_most=2) == 2  # only this process runs: both cores
    assert spare(cpus=2, others=1, at_most=2) == 1  # one other task: one core left
    assert spare(cpus=2, others=5, at_most=2) == 1  # busy: never fewer than one
    assert spare(cpus=8, others=1, at_most=2) == 2  # never more than asked
    assert spare(cpus=8, others=3, at_most=6) == 5


def test_idle_cpus_is_within_its_bounds():
    assert 1 <= idle_cpus(2) <= 2 and idle_cpus(1) == 1


def _in_a_daemon(q):
    from pipeline.run.cpu import idle_cpus

    q.put(idle_cpus(2))


def test_a_daemonic_worker_never_counts_on_processes_of_its_own():
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_in_a_daemon, args=(q,), daemon=True)
    p.start()
    assert q.get(timeout=60) == 1
    p.join(30)
